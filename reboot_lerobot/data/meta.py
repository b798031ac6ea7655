"""REBOOT's own per-dataset metadata, ``meta/reboot.json``, kept next to LeRobot's ``info.json``.

LeRobot's ``DatasetInfo`` is a closed dataclass, so provenance (kind, object, goal pose, how the rewards were
made) lives in a sibling file that ``push_to_hub`` uploads with the rest of ``meta/`` and stock readers
ignore.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

REBOOT_META_PATH = "meta/reboot.json"
FORMAT_VERSION = 1


def reboot_meta_path(root: str | Path) -> Path:
    return Path(root) / REBOOT_META_PATH


def read_reboot_meta(root: str | Path) -> dict[str, Any]:
    """The dataset's REBOOT metadata; ``{}`` for a dataset this toolkit did not write."""
    from reboot_lerobot.data.readable import REBOOT_META_FIX, read_json

    path = reboot_meta_path(root)
    if not path.exists():
        return {}
    return read_json(path, REBOOT_META_FIX)  # damaged: the error names the file and the fix


def write_reboot_meta(root: str | Path, meta: dict[str, Any]) -> None:
    """Write atomically (temp file, fsync, rename): a crash never leaves half a JSON file behind."""
    from reboot_lerobot.data.atomic import atomic_write_json

    payload = {"format_version": FORMAT_VERSION, **meta}
    atomic_write_json(reboot_meta_path(root), payload, indent=2, sort_keys=True, default=str)


# What a dataset was recorded for: appending episodes of another task or object would mislabel the earlier
# ones.
IDENTITY_KEYS = ("kind", "task", "object", "reward_type")


def check_identity(root: str | Path, requested: dict[str, Any]) -> None:
    """Refuse to append to a dataset recorded for another task, object, kind or reward (naming the field)."""
    on_disk = read_reboot_meta(root)
    diffs = [f"{k}: recorded {on_disk[k]!r}, requested {requested[k]!r}" for k in IDENTITY_KEYS
             if k in on_disk and k in requested and on_disk[k] != requested[k]]
    if diffs:
        raise ValueError(f"{root} was recorded for another run ({'; '.join(diffs)}); resume with the same "
                         f"settings, or write to a new output_dir / root")


def update_reboot_meta(root: str | Path, **fields: Any) -> dict[str, Any]:
    meta = read_reboot_meta(root)
    meta.update(fields)
    write_reboot_meta(root, meta)
    return meta
