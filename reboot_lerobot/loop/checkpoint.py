"""Checkpoints of the autonomous loop, laid out like lerobot-train's (`checkpoints/<step>/`,
`checkpoints/last`).

A checkpoint holds what cannot be re-derived: the policy and classifier weights (LeRobot pretrained folders),
the optimiser states, counters and every RNG. The online buffer is not in it: the task's replay dataset is
flushed episode by episode and is the source of truth, so a resumed run reloads its episodes, including any
recorded after the last checkpoint, and none is lost or counted twice.

Survives a kill at any moment: a checkpoint is written to a temporary folder, fsynced and renamed into place;
a save never deletes or renames a checkpoint that exists (saving a step again makes `<step>-1`), `last` moves
by an atomic symlink rename, and when `last` is missing or dangling the newest complete checkpoint is used.
The training state holds only tensors and plain Python values (RNG states converted, no numpy objects) and is
loaded with `torch.load(weights_only=True)`, so a crafted checkpoint cannot run code on resume. A damaged
checkpoint (a file cut short or overwritten) is named and skipped for the newest intact one before it
(`load_newest_intact`); a full disk stops the save with `NoSpaceError` naming the folder, the partial
checkpoint removed.
"""

from __future__ import annotations

import json
import logging
import os
import random
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from reboot_lerobot.data.atomic import fsync_dir, fsync_tree
from reboot_lerobot.data.checksums import folder_mismatches, write_folder_manifest
from reboot_lerobot.data.readable import CONFIG, check_pretrained, check_torch_zip, read_json
from reboot_lerobot.errors import DamagedFileError, NoSpaceError, disk_full, no_space_in
from reboot_lerobot.failpoints import kill_point

logger = logging.getLogger(__name__)

LAST = "last"
STATE_FILE = "training_state.pt"
COUNTERS_FILE = "counters.json"
_TMP_PREFIX = ".tmp-"
_LINK_TMP = ".last-tmp"
_NAME = re.compile(r"^(\d+)(?:-(\d+))?$")  # <step> or <step>-<n> (the n-th re-save of that step)


def rng_state(np_rng: np.random.Generator) -> dict[str, Any]:
    """Every RNG as tensors and plain Python values (loadable with `weights_only=True`)."""
    name, keys, pos, has_gauss, cached = np.random.get_state()
    version, mt, gauss = random.getstate()
    return {
        "python": {"version": version, "state": torch.tensor(mt, dtype=torch.int64), "gauss": gauss},
        "numpy_global": {"name": name, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                         "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
        "numpy": json.loads(json.dumps(np_rng.bit_generator.state)),
        "torch": torch.get_rng_state(),
    }


def restore_rng(state: dict[str, Any], np_rng: np.random.Generator) -> None:
    py = state["python"]
    random.setstate((py["version"], tuple(int(x) for x in py["state"].tolist()), py["gauss"]))
    g = state["numpy_global"]
    np.random.set_state((g["name"], g["keys"].numpy().astype(np.uint32), g["pos"], g["has_gauss"],
                         g["cached_gaussian"]))
    np_rng.bit_generator.state = state["numpy"]
    torch.set_rng_state(state["torch"])


def _ckpt_root(root: Path) -> Path:
    return Path(root) / "checkpoints"


def _order(path: Path) -> tuple[int, int]:
    m = _NAME.match(path.name)
    return (int(m.group(1)), int(m.group(2) or 0)) if m else (-1, -1)


def is_complete(path: Path) -> bool:
    """A checkpoint folder renamed into place with its state and readable counters."""
    if not path.is_dir() or not _NAME.match(path.name) or not (path / STATE_FILE).is_file():
        return False
    try:
        json.loads((path / COUNTERS_FILE).read_text())
    except (OSError, ValueError):
        return False
    return True


def complete_checkpoints(root: Path) -> list[Path]:
    """Complete checkpoints, oldest first."""
    ckpt_root = _ckpt_root(root)
    if not ckpt_root.is_dir():
        return []
    return sorted((p for p in ckpt_root.iterdir() if not p.is_symlink() and is_complete(p)), key=_order)


def clean_stale(root: Path) -> list[str]:
    """Remove temporary folders of checkpoints a kill interrupted (never renamed, so never pointed at)."""
    ckpt_root = _ckpt_root(root)
    removed = []
    if not ckpt_root.is_dir():
        return removed
    for p in ckpt_root.iterdir():
        if p.name.startswith(_TMP_PREFIX) and p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
            removed.append(p.name)
        elif p.name == _LINK_TMP and (p.is_symlink() or p.exists()):
            p.unlink()
            removed.append(p.name)
    if removed:
        logger.warning("removed unfinished checkpoint leftovers in %s: %s", ckpt_root, removed)
    return removed


def save_checkpoint(root: Path, step: int, pretrained: dict[str, Any], training_state: dict[str, Any],
                    counters: dict[str, Any]) -> Path:
    """Write `root/checkpoints/<step>/` (temp folder, fsync, rename) and point `last` at it.

    `pretrained`: name -> object with `save_pretrained(dir)` (policy, classifier).
    `training_state`: tensors and plain Python values (optimisers, RNG); `counters`: JSON-able progress.
    """
    ckpt_root = _ckpt_root(root)
    ckpt_root.mkdir(parents=True, exist_ok=True)
    clean_stale(root)
    name, n = f"{step:09d}", 0
    while (ckpt_root / name).exists() or (ckpt_root / name).is_symlink():
        n += 1
        name = f"{step:09d}-{n}"
    final = ckpt_root / name
    tmp = ckpt_root / f"{_TMP_PREFIX}{name}"
    try:
        tmp.mkdir()
        for key, obj in pretrained.items():
            obj.save_pretrained(tmp / key)
        torch.save(training_state, tmp / STATE_FILE)
        (tmp / COUNTERS_FILE).write_text(json.dumps(counters, indent=2))
        write_folder_manifest(tmp)  # flipped bytes in a weight file are then refused, not loaded
        fsync_tree(tmp)
    # torch's zip writer says "unexpected pos", not ENOSPC, on a full disk
    except (OSError, RuntimeError) as exc:
        need = _checkpoint_bytes(pretrained, training_state)
        full = no_space_in(exc) or disk_full(ckpt_root, need)
        # the partial checkpoint goes: its space back, nothing half-written
        shutil.rmtree(tmp, ignore_errors=True)
        if full:
            raise NoSpaceError(ckpt_root, f"writing checkpoint {name}", need,
                               kept="the earlier checkpoints and the replay dataset are intact",
                               rerun="rerun the same command with --resume=true") from exc
        raise
    kill_point("checkpoint.written")
    os.replace(tmp, final)
    fsync_dir(ckpt_root)
    kill_point("checkpoint.renamed")  # between the folder's rename and the link's
    tmp_link = ckpt_root / _LINK_TMP
    if tmp_link.is_symlink() or tmp_link.exists():
        tmp_link.unlink()
    tmp_link.symlink_to(final.name)
    os.replace(tmp_link, ckpt_root / LAST)
    fsync_dir(ckpt_root)
    return final


def _checkpoint_bytes(pretrained: dict[str, Any], training_state: Any) -> int:
    """About what a checkpoint takes on disk: the bytes of every tensor in it."""

    def size(obj: Any) -> int:
        if isinstance(obj, torch.Tensor):
            return obj.numel() * obj.element_size()
        if isinstance(obj, dict):
            return sum(size(v) for v in obj.values())
        if isinstance(obj, list | tuple):
            return sum(size(v) for v in obj)
        return 0

    weights = sum(size(obj.state_dict()) for obj in pretrained.values() if hasattr(obj, "state_dict"))
    return weights + size(training_state)


def last_checkpoint(root: Path) -> Path | None:
    """The checkpoint `last` points at, or the newest complete one when `last` is missing or dangling."""
    link = _ckpt_root(root) / LAST
    if link.is_symlink() or link.exists():
        target = link.resolve()
        if is_complete(target):
            return target
    done = complete_checkpoints(root)
    if done:
        logger.warning("%s does not point at a complete checkpoint; using the newest complete one, %s", link,
                       done[-1])
        return done[-1]
    return None


def load_checkpoint(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """(training_state, counters) of a checkpoint folder; the pretrained folders are loaded by their
    owners."""
    path = Path(path)
    fix = damaged_fix(path)
    check_torch_zip(path / STATE_FILE, fix)  # cut short or overwritten: damage, named as such
    try:
        state = torch.load(path / STATE_FILE, weights_only=True)
    except Exception as e:  # noqa: BLE001 (torch raises UnpicklingError, RuntimeError, ... on unsafe content)
        raise ValueError(
            f"{path / STATE_FILE} cannot be loaded safely (weights_only=True): {e}. It was written "
            "by an older version or not by reboot-train; nothing in it was executed. Start a new "
            "--output_dir, or resume from a checkpoint this version wrote"
        ) from e
    counters = read_json(path / COUNTERS_FILE, fix)
    return state, counters


def damaged_fix(path: Path) -> str:
    return (
        f"move {path} aside (or restore it); --resume=true then uses the newest intact checkpoint before it, "
        "or the replay dataset alone when none is left"
    )


def load_newest_intact(root: Path) -> tuple[Path, dict[str, Any], dict[str, Any]] | None:
    """(checkpoint, training_state, counters) of the newest checkpoint whose every file reads back (its state,
    counters and pretrained folders: config.json, model.safetensors), trying `last` first; a damaged one is
    named in the log and the one before it is used. None without checkpoints; `DamagedFileError` when all are
    damaged."""
    first = last_checkpoint(root)
    if first is None:
        return None
    damaged: list[DamagedFileError] = []
    for ckpt in [first, *(p for p in reversed(complete_checkpoints(root)) if p.resolve() != first.resolve())]:
        try:
            for bad, cause in list(folder_mismatches(ckpt).items())[:1]:
                raise DamagedFileError(bad, cause, damaged_fix(ckpt))
            for sub in sorted(p for p in ckpt.iterdir() if p.is_dir() and (p / CONFIG).exists()):
                check_pretrained(sub, damaged_fix(ckpt))
            state, counters = load_checkpoint(ckpt)
        except DamagedFileError as e:
            logger.warning("%s", e)
            damaged.append(e)
            continue
        if damaged:
            logger.warning("resuming from the older checkpoint %s instead: %s", ckpt,
                           "; ".join(f"{e.path} is damaged" for e in damaged))
        return ckpt, state, counters
    raise DamagedFileError(
        _ckpt_root(root),
        "every checkpoint in it: " + "; ".join(f"{e.path}: {e.cause}" for e in damaged),
        f"move {_ckpt_root(root)} aside; --resume=true then resumes from the replay dataset "
        "alone (the networks start afresh)",
    )


def prune_checkpoints(root: Path, keep: int) -> None:
    """Keep the newest `keep` complete checkpoints; the one `last` points at always survives."""
    last = last_checkpoint(root)
    done = complete_checkpoints(root)
    for p in done[:-keep] if keep > 0 else []:
        if last is None or p.resolve() != last:
            shutil.rmtree(p)
