"""Checkpoints of the autonomous loop, laid out like lerobot-train's (`checkpoints/<step>/`, `checkpoints/last`).

A checkpoint holds what cannot be re-derived: the policy and classifier weights (LeRobot pretrained folders), the
optimiser states, counters and every RNG. The online buffer is not in it: the task's replay dataset is flushed
episode by episode and is the source of truth, so a resumed run reloads its episodes, including any recorded
after the last checkpoint, and none is lost or counted twice.
"""

from __future__ import annotations

import json
import os
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

LAST = "last"
STATE_FILE = "training_state.pt"
COUNTERS_FILE = "counters.json"


def rng_state(np_rng: np.random.Generator) -> dict[str, Any]:
    return {
        "python": random.getstate(),
        "numpy_global": np.random.get_state(),
        "numpy": np_rng.bit_generator.state,
        "torch": torch.get_rng_state(),
    }


def restore_rng(state: dict[str, Any], np_rng: np.random.Generator) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy_global"])
    np_rng.bit_generator.state = state["numpy"]
    torch.set_rng_state(state["torch"])


def save_checkpoint(root: Path, step: int, pretrained: dict[str, Any], training_state: dict[str, Any],
                    counters: dict[str, Any]) -> Path:
    """Write `root/checkpoints/<step>/` atomically (temp dir, then rename) and point `last` at it.

    `pretrained`: name -> object with `save_pretrained(dir)` (policy, classifier).
    `training_state`: picklable torch state (optimisers, RNG); `counters`: JSON-able progress.
    """
    ckpt_root = Path(root) / "checkpoints"
    ckpt_root.mkdir(parents=True, exist_ok=True)
    final = ckpt_root / f"{step:09d}"
    tmp = ckpt_root / f".tmp-{step:09d}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    for name, obj in pretrained.items():
        obj.save_pretrained(tmp / name)
    torch.save(training_state, tmp / STATE_FILE)
    (tmp / COUNTERS_FILE).write_text(json.dumps(counters, indent=2))
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    link = ckpt_root / LAST
    tmp_link = ckpt_root / ".last-tmp"
    if tmp_link.is_symlink() or tmp_link.exists():
        tmp_link.unlink()
    tmp_link.symlink_to(final.name)
    os.replace(tmp_link, link)
    return final


def last_checkpoint(root: Path) -> Path | None:
    link = Path(root) / "checkpoints" / LAST
    return link.resolve() if link.exists() else None


def load_checkpoint(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """(training_state, counters) of a checkpoint folder; the pretrained folders are loaded by their owners."""
    path = Path(path)
    state = torch.load(path / STATE_FILE, weights_only=False)
    counters = json.loads((path / COUNTERS_FILE).read_text())
    return state, counters


def prune_checkpoints(root: Path, keep: int) -> None:
    """Keep the newest `keep` checkpoints (the one `last` points at always survives)."""
    ckpt_root = Path(root) / "checkpoints"
    last = last_checkpoint(root)
    steps = sorted(p for p in ckpt_root.iterdir() if p.is_dir() and p.name.isdigit())
    for p in steps[:-keep] if keep > 0 else []:
        if last is None or p.resolve() != last:
            shutil.rmtree(p)
