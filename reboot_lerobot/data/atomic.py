"""Durable writes: a file is replaced whole or not at all, and survives a power cut once the call returns.

Every writer of a file that a kill could otherwise leave half-written (metadata JSON, repaired parquet files,
``eval.csv``, checkpoints) goes through here: write a temporary file in the same folder, fsync it, rename it
over the target, fsync the folder so the rename itself is on disk.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

TMP_PREFIX = ".tmp-"


def fsync_dir(path: str | Path) -> None:
    """Flush a folder's entries (a rename or a new file in it) to disk."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_tree(path: str | Path) -> None:
    """fsync every file and folder under ``path`` (a checkpoint folder before it is renamed into place)."""
    path = Path(path)
    for dirpath, _dirs, files in os.walk(path):
        for name in files:
            fd = os.open(Path(dirpath) / name, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        fsync_dir(dirpath)


def atomic_write(path: str | Path, write: Callable[[Path], None],
                 before_replace: Callable[[Path, Path], None] | None = None) -> None:
    """Call ``write(tmp_path)``, then fsync and rename ``tmp_path`` over ``path``; on error nothing changes.
    ``before_replace(tmp_path, path)`` runs between the fsync and the rename (a checksum manifest accepts the
    new file's digest there, so that a kill on either side of the rename leaves an accepted file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=TMP_PREFIX + path.name + ".")
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        fd = os.open(tmp_path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        if before_replace is not None:
            before_replace(tmp_path, path)
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    atomic_write(path, lambda tmp: tmp.write_bytes(data))


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write(path, lambda tmp: tmp.write_text(text))


def atomic_write_json(path: str | Path, payload: Any, **kwargs: Any) -> None:
    kwargs.setdefault("indent", 4)
    kwargs.setdefault("ensure_ascii", False)
    atomic_write_text(path, json.dumps(payload, **kwargs))


def atomic_write_parquet(
    path: str | Path, table: Any, before_replace: Callable[[Path, Path], None] | None = None, **kwargs: Any
) -> None:
    import pyarrow.parquet as pq

    atomic_write(path, lambda tmp: pq.write_table(table, tmp, **kwargs), before_replace)
