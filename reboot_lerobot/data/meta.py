"""REBOOT's own per-dataset metadata, ``meta/reboot.json``, kept next to LeRobot's ``info.json``.

LeRobot's ``DatasetInfo`` is a closed dataclass, so provenance (kind, object, goal pose, how the rewards were
made) lives in a sibling file that ``push_to_hub`` uploads with the rest of ``meta/`` and stock readers ignore.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

REBOOT_META_PATH = "meta/reboot.json"
FORMAT_VERSION = 1


def reboot_meta_path(root: str | Path) -> Path:
    return Path(root) / REBOOT_META_PATH


def read_reboot_meta(root: str | Path) -> dict[str, Any]:
    """The dataset's REBOOT metadata; ``{}`` for a dataset this toolkit did not write."""
    path = reboot_meta_path(root)
    if not path.exists():
        return {}
    with open(path) as f:
        return json.load(f)


def write_reboot_meta(root: str | Path, meta: dict[str, Any]) -> None:
    """Write atomically (temp file + rename): a crash never leaves half a JSON file behind."""
    path = reboot_meta_path(root)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format_version": FORMAT_VERSION, **meta}
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".reboot.", suffix=".json")
    with os.fdopen(fd, "w") as f:
        json.dump(payload, f, indent=2, sort_keys=True, default=str)
    os.replace(tmp, path)


def update_reboot_meta(root: str | Path, **fields: Any) -> dict[str, Any]:
    meta = read_reboot_meta(root)
    meta.update(fields)
    write_reboot_meta(root, meta)
    return meta
