"""Fixtures for the Hub tests: a loopback Hub server per test, with huggingface_hub pointed at it.

huggingface_hub reads ``HF_ENDPOINT`` and ``HF_HUB_OFFLINE`` once, at import (the suite's conftest sets
``HF_HUB_OFFLINE=1`` before that), so the fixture patches the constants it read; subprocesses get the
environment from ``hub.env()``. Connections to anything but 127.0.0.1 are refused in-process, so a test can
never reach the real Hub.
"""

from __future__ import annotations

import hashlib
import os
import socket
import uuid
from pathlib import Path

import numpy as np
import pytest
from hub_server import HubServer

from reboot_lerobot.data.meta import update_reboot_meta
from reboot_lerobot.data.writer import EpisodeWriter

TOKEN, OTHER_TOKEN = "hf_test_alice", "hf_test_bob"


class Hub(HubServer):
    def env(self, **extra: str) -> dict[str, str]:
        """The environment for a subprocess that should talk to this server."""
        env = {**os.environ, "HF_ENDPOINT": self.url, "HF_HUB_OFFLINE": "0", "HF_TOKEN": TOKEN}
        env.update(extra)
        return env


def online(monkeypatch, url: str) -> None:
    """Point this process's huggingface_hub at ``url`` and leave offline mode."""
    from huggingface_hub import constants

    monkeypatch.setattr(constants, "ENDPOINT", url)
    monkeypatch.setattr(
        constants, "HUGGINGFACE_CO_URL_TEMPLATE", url + "/{repo_id}/resolve/{revision}/{filename}"
    )
    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
    monkeypatch.setenv("HF_HUB_OFFLINE", "0")
    monkeypatch.setenv("HF_ENDPOINT", url)


def offline(monkeypatch) -> None:
    from huggingface_hub import constants

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", True)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")


@pytest.fixture(autouse=True)
def _loopback_only(monkeypatch):
    real = socket.socket.connect

    def connect(self, address):
        if self.family in (socket.AF_INET, socket.AF_INET6) and address[0] not in (
            "127.0.0.1",
            "::1",
            "localhost",
        ):
            raise ConnectionRefusedError(f"the Hub tests are loopback-only; refused {address}")
        return real(self, address)

    monkeypatch.setattr(socket.socket, "connect", connect)


@pytest.fixture
def hub(monkeypatch):
    server = Hub(tokens={TOKEN: "alice", OTHER_TOKEN: "bob"}).start()
    online(monkeypatch, server.url)
    monkeypatch.setenv("HF_TOKEN", TOKEN)
    yield server
    server.stop()


@pytest.fixture
def repo_name():
    """A repo id no other test used (the HF cache lives for the whole session)."""
    return lambda stem: f"alice/{stem}_{uuid.uuid4().hex[:8]}"


def _random_frame(feats: dict, rng) -> dict:
    out = {}
    for k, ft in feats.items():
        if ft["dtype"] in ("image", "video"):
            out[k] = rng.integers(0, 255, tuple(ft["shape"]), dtype=np.uint8)
        else:
            out[k] = rng.normal(size=tuple(ft["shape"])).astype(ft["dtype"])
    return out


def write_dataset(root: Path, feats: dict, meta: dict, episodes: int, steps: int, task: str) -> Path:
    rng = np.random.default_rng(0)
    with EpisodeWriter(root, "local/" + root.name, feats, background=False, reboot_meta=meta) as w:
        for _ in range(episodes):
            for _ in range(steps):
                w.add_frame({**_random_frame(feats, rng), "task": task})
            w.save_episode()
    return root


@pytest.fixture(scope="session")
def local_datasets(tmp_path_factory) -> dict[str, Path]:
    """A reset-demo set, a goal set and a replay (16-32 px, a few episodes each, one file set per episode)."""
    from fakes.replay_datasets import write_replay_dataset

    from reboot_lerobot.data import schemas as S

    base = tmp_path_factory.mktemp("hub_local")
    replay = write_replay_dataset(base / "replay", size=32, episodes=3, steps=3)
    update_reboot_meta(replay, kind="replay", task="t_pipe", object="t_pipe")
    return {
        "reset_demos": write_dataset(
            base / "reset_demos",
            S.reset_demo_features(16),
            {"kind": "reset_demos", "object": "t_pipe", "collection": "test"},
            2,
            4,
            "t_pipe",
        ),
        "goal_images": write_dataset(
            base / "goal_images",
            S.goal_features(32),
            {"kind": "goal_images", "task": "t_pipe", "object": "t_pipe"},
            2,
            3,
            "t_pipe",
        ),
        "replay": replay,
    }


def tree_digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def push(monkeypatch, root: Path, repo_id: str, *flags: str) -> str:
    """`reboot-push` in this process (its real main: flag parsing, error handling, exit code)."""
    import sys

    from reboot_lerobot.cli import push as push_cli

    monkeypatch.setattr(sys, "argv", ["reboot-push", f"--root={root}", f"--repo_id={repo_id}", *flags])
    push_cli.main()
    return repo_id
