"""Checkpoints survive a kill between any two steps and load nothing executable; eval.csv is written
atomically."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from reboot_lerobot.learner.metrics import MetricsLog, read_eval_csv, truncate_eval_csv
from reboot_lerobot.loop import checkpoint as C


class _Weights:
    """Stands in for a policy: `save_pretrained` writes one file."""

    def __init__(self, value: float):
        self.value = value

    def save_pretrained(self, path: Path) -> None:
        path.mkdir(parents=True)
        (path / "w.json").write_text(json.dumps(self.value))


def _save(root: Path, step: int, value: float = 0.0) -> Path:
    return C.save_checkpoint(
        root,
        step,
        {"policy": _Weights(value)},
        {"rng": C.rng_state(np.random.default_rng(0))},
        {"env_steps": step, "value": value},
    )


def test_resaving_a_step_never_touches_the_checkpoint_last_points_at(tmp_path: Path, monkeypatch) -> None:
    """The end-of-run save of the step just checkpointed, killed inside its rename: `last` still loads."""
    first = _save(tmp_path, 30, value=1.0)
    real_replace = os.replace

    def killed_at_the_folder_rename(src, dst):
        if Path(src).name.startswith(".tmp-"):
            raise KeyboardInterrupt("SIGKILL here")
        real_replace(src, dst)

    monkeypatch.setattr(C.os, "replace", killed_at_the_folder_rename)
    with pytest.raises(KeyboardInterrupt):
        _save(tmp_path, 30, value=2.0)
    monkeypatch.setattr(C.os, "replace", real_replace)
    last = C.last_checkpoint(tmp_path)
    assert last == first and C.load_checkpoint(last)[1]["value"] == 1.0
    # the stale temporary folder is cleaned, the re-save gets its own name
    again = _save(tmp_path, 30, value=2.0)
    assert again.name == "000000030-1" and first.exists() and C.last_checkpoint(tmp_path) == again
    assert not [p for p in (tmp_path / "checkpoints").iterdir() if p.name.startswith(".tmp-")]


def test_last_falls_back_to_the_newest_complete_checkpoint(tmp_path: Path) -> None:
    _save(tmp_path, 10)
    newest = _save(tmp_path, 20)
    link = tmp_path / "checkpoints" / C.LAST
    link.unlink()
    link.symlink_to("000000099")  # dangling, as a kill between the folder and link renames can leave it
    assert C.last_checkpoint(tmp_path) == newest
    (newest / C.COUNTERS_FILE).write_text("{")  # and a damaged newest one is skipped
    assert C.last_checkpoint(tmp_path).name == "000000010"


def test_prune_keeps_last_and_the_newest(tmp_path: Path) -> None:
    for step in (10, 20, 30):
        _save(tmp_path, step)
    C.prune_checkpoints(tmp_path, keep=1)
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["000000030", "last"]


def test_a_crafted_training_state_is_not_executed(tmp_path: Path) -> None:
    ckpt = _save(tmp_path, 10)
    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    torch.save({"rng": Payload()}, ckpt / C.STATE_FILE)  # a valid torch file whose pickle runs a command
    with pytest.raises(ValueError, match="cannot be loaded safely"):
        C.load_checkpoint(ckpt)
    assert not marker.exists()


def test_rng_state_round_trips_through_a_safe_load(tmp_path: Path) -> None:
    import random

    rng = np.random.default_rng(7)
    ckpt = C.save_checkpoint(tmp_path, 5, {}, {"rng": C.rng_state(rng)}, {})
    expected = (random.random(), np.random.rand(), rng.random(), torch.rand(1).item())
    state, _ = C.load_checkpoint(ckpt)
    C.restore_rng(state["rng"], rng)
    assert (random.random(), np.random.rand(), rng.random(), torch.rand(1).item()) == expected


def test_eval_csv_is_replaced_whole_or_not_at_all(tmp_path: Path, monkeypatch) -> None:
    from reboot_lerobot.data import atomic

    log = MetricsLog(tmp_path, tensorboard=False)
    log.log_eval({"env_steps": 30, "wall_s": 1.5, "success_rate": 0.5})
    before = (tmp_path / "eval.csv").read_bytes()

    def killed(src, dst):
        raise KeyboardInterrupt("SIGKILL here")

    monkeypatch.setattr(atomic.os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        log.log_eval({"env_steps": 60, "wall_s": 3.0, "success_rate": 1.0})
    assert (tmp_path / "eval.csv").read_bytes() == before  # no half line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval.csv"]


def test_eval_csv_with_a_line_cut_short_by_an_older_version_still_resumes(tmp_path: Path) -> None:
    path = tmp_path / "eval.csv"
    path.write_text("env_steps,wall_s,success_rate\n30,1.5,0.5\n60,3.")
    assert [r["env_steps"] for r in read_eval_csv(path)] == [30.0]
    truncate_eval_csv(path, 45)
    assert path.read_text() == "env_steps,wall_s,success_rate\n30,1.5,0.5\n"
