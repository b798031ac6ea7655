"""A folder beside a dataset where repair sets aside, byte for byte, what it could not keep in the dataset.

Nothing a user recorded is deleted: an unreadable file, or one that held an episode repair had to drop, is
moved (or, when the file also holds kept episodes, copied before it is rewritten) to
``<root>.quarantine/<UTC time>/<same relative path>``, with a ``manifest.json`` naming every file and episode
and why. Moving it back restores the dataset as it was.
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from reboot_lerobot.data.atomic import atomic_write_json, fsync_dir


def quarantine_root(root: str | Path) -> Path:
    root = Path(root)
    return root.parent / f"{root.name}.quarantine"


@dataclass
class Quarantine:
    """Set files of the dataset at ``root`` aside; the dated folder is created on first use."""

    root: Path
    folder: Path | None = None
    entries: list[dict] = field(default_factory=list)

    def _target(self, path: Path) -> Path:
        if self.folder is None:
            stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
            folder = quarantine_root(self.root) / stamp
            n = 1
            while folder.exists():
                folder = quarantine_root(self.root) / f"{stamp}-{n}"
                n += 1
            folder.mkdir(parents=True)
            self.folder = folder
        target = self.folder / path.relative_to(self.root)
        target.parent.mkdir(parents=True, exist_ok=True)
        return target

    def move(self, path: Path, reason: str, episodes: list[int] | None = None) -> str:
        """Move ``path`` out of the dataset (a rename: same bytes, same file)."""
        target = self._target(path)
        try:
            os.replace(path, target)
        except OSError:  # another filesystem: copy, flush, then remove the original
            shutil.copy2(path, target)
            _fsync(target)
            path.unlink()
        fsync_dir(target.parent)
        fsync_dir(path.parent)
        return self._record(path, reason, episodes, "moved")

    def copy(self, path: Path, reason: str, episodes: list[int] | None = None) -> str:
        """Keep a byte-for-byte copy of ``path`` before repair rewrites it without some of its rows."""
        target = self._target(path)
        shutil.copy2(path, target)
        _fsync(target)
        fsync_dir(target.parent)
        return self._record(path, reason, episodes, "copied")

    def _record(self, path: Path, reason: str, episodes: list[int] | None, how: str) -> str:
        rel = str(path.relative_to(self.root))
        self.entries.append({"path": rel, "how": how, "reason": reason, "episodes": sorted(episodes or [])})
        self.write_manifest()
        return rel

    def write_manifest(self, **extra: object) -> None:
        if self.folder is not None:
            atomic_write_json(self.folder / "manifest.json",
                              {"dataset": str(self.root), "entries": self.entries, **extra}, indent=2)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
