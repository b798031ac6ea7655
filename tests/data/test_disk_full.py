"""A full disk, while recording or at a checkpoint, is reported as "no space left on <path>" with the space
needed, never as the KeyError / "unexpected pos" it causes further down; what was saved before stays intact.

On a real small disk (a tmpfs, where the tests run as root and may mount one), else with ENOSPC raised by
hand.
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from reboot_lerobot.cli.entry import run_cli
from reboot_lerobot.data import schemas as S
from reboot_lerobot.errors import NoSpaceError
from reboot_lerobot.loop import checkpoint as C


@pytest.fixture
def small_disk(tmp_path: Path):
    """A 1 MB tmpfs: a real full disk (mounting it needs root, as make test runs in CI)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True
    )
    assert mounted.returncode == 0, (
        f"cannot mount a 1 MB tmpfs on {mnt} ({mounted.stderr.decode().strip()}): "
        "run the disk-full tests as root"
    )
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def _frame(rng: np.random.Generator, ep: int, t: int) -> dict:
    return {S.STATE: np.full(19, ep, np.float32),
            "observation.images.overhead": rng.integers(0, 255, (32, 32, 3), dtype=np.uint8),
            "observation.images.palm": rng.integers(0, 255, (32, 32, 3), dtype=np.uint8),
            S.ACTION: np.full(16, t, np.float32), S.REWARD: np.array([t], np.float32),
            S.DONE: np.array([False]), S.TRUNCATED: np.array([False]), S.SUCCESS: np.array([False]),
            S.REWARD_SOURCE: np.array([1]), S.IS_FINAL_OBS: np.array([False]), "task": "t_pipe"}


def test_disk_full_while_recording_names_the_root_and_keeps_every_saved_episode(small_disk, tmp_path, capsys):
    from lerobot.datasets import LeRobotDataset

    from reboot_lerobot.data.writer import EpisodeWriter

    root = small_disk / "replay"
    saved: list[int] = []
    w = EpisodeWriter(root, "local/full", S.replay_features(image_size=32), on_episode_saved=saved.append,
                      reboot_meta={"kind": "replay", "task": "t_pipe"})
    rng = np.random.default_rng(0)

    def record_until_full() -> None:
        try:
            for ep in range(500):
                for t in range(12):
                    w.add_frame(_frame(rng, ep, t))
                w.save_episode()
                w.flush()
        finally:
            w.close()

    with pytest.raises(SystemExit) as exit_info:  # through a command's error handling: one line
        run_cli(record_until_full, prog="reboot-record")
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_info.value.code == 1 and len(err) == 1, err
    assert (
        f"no space left on {root} (" in err[0]
        and "MB needed" in err[0]
        and "saved before is intact" in err[0]
    )
    assert len(saved) >= 2
    # on a disk with room: reopened (the open episode dropped), every saved one there
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    EpisodeWriter(copy, "local/full", S.replay_features(image_size=32),
                  reboot_meta={"kind": "replay", "task": "t_pipe"}).close()
    ds = LeRobotDataset("local/full", root=copy, video_backend="pyav")
    assert ds.meta.total_episodes == len(saved) and float(
        ds[12 * len(saved) - 1]["observation.state"][0]
    ) == (len(saved) - 1)


def test_disk_full_at_a_checkpoint_names_the_folder_and_the_space_needed(small_disk):
    first = C.save_checkpoint(small_disk / "run", 5, {}, {"w": torch.zeros(1000)}, {"env_steps": 5})
    with pytest.raises(
        NoSpaceError,
        match=rf"no space left on {small_disk / 'run' / 'checkpoints'} \(.*about "
        r"4\.0 MB needed\) while writing checkpoint 000000010",
    ):
        C.save_checkpoint(small_disk / "run", 10, {}, {"w": torch.zeros(1_000_000)}, {"env_steps": 10})
    assert C.last_checkpoint(small_disk / "run") == first and C.load_checkpoint(first)[1] == {"env_steps": 5}
    assert sorted(p.name for p in (small_disk / "run" / "checkpoints").iterdir()) == ["000000005", "last"]


def test_enospc_at_a_checkpoint_is_named_without_a_small_disk(tmp_path, monkeypatch):
    """The same where no tmpfs can be mounted: the write raises ENOSPC as a full disk would."""
    def full(*_args, **_kw):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(C.torch, "save", full)
    with pytest.raises(NoSpaceError, match=rf"no space left on {tmp_path / 'run' / 'checkpoints'}"):
        C.save_checkpoint(tmp_path / "run", 10, {}, {"w": torch.zeros(10)}, {"env_steps": 10})
    assert not [p for p in (tmp_path / "run" / "checkpoints").iterdir()]  # the partial checkpoint is gone
