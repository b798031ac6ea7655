"""A sha256 of every sealed file, so that flipped bytes are detected instead of trusted.

A kill can only leave the episode in progress unfinished, and every file of an earlier episode is sealed
(closed, footer on disk) before the next begins. What a kill cannot do is change a sealed file's bytes: when a
sealed file no longer matches the digest recorded when it was sealed, it is damage (a disk, a copy, a hand),
refused or set aside like a truncation, never taken for the open episode. `meta/reboot_checksums.json` maps
each sealed file (relative path) to its accepted digests. A file this toolkit rewrites in place (repair's
renumbering, the reward freeze) is rewritten through a temporary file whose digest is accepted *before* the
rename and becomes the only one after it, so a kill on either side of the rename leaves a file the manifest
accepts.

Checkpoints carry their own `checksums.json` (every file of the folder), written before the folder is renamed
into place.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from pathlib import Path

from reboot_lerobot.data.atomic import atomic_write_json

MANIFEST = "meta/reboot_checksums.json"
# what an episode seals; info/stats/tasks are rewritten live
SEALED_DIRS = ("data", "meta/episodes", "videos")
_CHUNK = 1 << 20


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(_CHUNK):
            digest.update(block)
    return digest.hexdigest()


def read_manifest(root: Path) -> dict[str, list[str]]:
    """Relative path -> accepted sha256 digests; {} for a dataset written before checksums (nothing to
    check)."""
    path = Path(root) / MANIFEST
    try:
        raw = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    except (OSError, ValueError, UnicodeDecodeError) as e:
        from reboot_lerobot.errors import DamagedFileError

        raise DamagedFileError(path, f"unreadable ({e})", "delete it: the next open records the sealed files "
                               "afresh (their damage, if any, then goes unnoticed)") from e
    return {k: list(v) for k, v in raw.get("files", {}).items()}


def _write(root: Path, files: dict[str, list[str]]) -> None:
    atomic_write_json(
        Path(root) / MANIFEST, {"algorithm": "sha256", "files": dict(sorted(files.items()))}, indent=0
    )


def sealed_files(root: Path) -> list[Path]:
    root = Path(root)
    return sorted(
        p for d in SEALED_DIRS for p in (root / d).rglob("*") if p.is_file() and not p.name.startswith(".")
    )


def record_new(root: Path, exclude: Iterable[Path] = ()) -> list[str]:
    """Record the digest of every sealed-kind file the manifest does not list yet (the episode just
    sealed)."""
    root = Path(root)
    files = read_manifest(root)
    skip = {Path(p).resolve() for p in exclude}
    added = []
    for p in sealed_files(root):
        rel = str(p.relative_to(root))
        if rel not in files and p.resolve() not in skip:
            files[rel] = [file_sha256(p)]
            added.append(rel)
    if added:
        _write(root, files)
    return added


def mismatched(root: Path) -> dict[Path, str]:
    """Listed files whose bytes no longer match a recorded digest (path -> cause). Missing files are not
    listed here: the dataset's own consistency check finds them."""
    root = Path(root)
    bad = {}
    for rel, digests in read_manifest(root).items():
        p = root / rel
        if p.is_file() and file_sha256(p) not in digests:
            bad[p] = "its bytes differ from the sha256 recorded when it was sealed"
    return bad


def accept(root: Path, path: Path, digest: str) -> None:
    """Accept `digest` for `path` besides what is recorded (before a rewrite's rename)."""
    root = Path(root)
    files = read_manifest(root)
    rel = str(Path(path).relative_to(root))
    if rel in files and digest not in files[rel]:
        files[rel].append(digest)
        _write(root, files)


def settle(root: Path, paths: Iterable[Path]) -> None:
    """After rewrites and removals: each listed path that exists keeps only its present digest; gone ones
    go."""
    root = Path(root)
    files = read_manifest(root)
    if not files:
        return
    for p in paths:
        p = Path(p)
        rel = str(p.relative_to(root)) if p.is_absolute() else str(p)
        if rel not in files:
            continue
        if (root / rel).is_file():
            files[rel] = [file_sha256(root / rel)]
        else:
            del files[rel]
    _write(root, files)


def forget(root: Path, rels: Iterable[str]) -> None:
    """Drop entries (what a kill before a seal's record leaves: the files are there, the digests not yet)."""
    files = read_manifest(root)
    for rel in rels:
        files.pop(rel, None)
    _write(root, files)


def forget_missing(root: Path) -> None:
    """Drop entries whose file is gone. Only after the dataset's consistency check (repair): a missing sealed
    file is damage that check reports; once it has been set aside its entry must not outlive it."""
    files = read_manifest(root)
    gone = [rel for rel in files if not (Path(root) / rel).is_file()]
    if gone:
        forget(root, gone)


def rewrite_hook(root: Path | None):
    """An `atomic_write(before_replace=...)` hook accepting the new file's digest before its rename."""
    if root is None:
        return None

    def hook(tmp: Path, target: Path) -> None:
        if (Path(root) / MANIFEST).exists() and str(target.relative_to(root)) in read_manifest(root):
            accept(root, target, file_sha256(tmp))

    return hook


# ---- checkpoints -------------------------------------------------------------------------------------------
CHECKPOINT_MANIFEST = "checksums.json"


def write_folder_manifest(folder: Path) -> None:
    """sha256 of every file under a folder about to be renamed into place (a checkpoint)."""
    folder = Path(folder)
    files = {str(p.relative_to(folder)): file_sha256(p) for p in sorted(folder.rglob("*"))
             if p.is_file() and p.name != CHECKPOINT_MANIFEST}
    (folder / CHECKPOINT_MANIFEST).write_text(json.dumps({"algorithm": "sha256", "files": files}, indent=0))


def folder_mismatches(folder: Path) -> dict[Path, str]:
    """Files of a checkpoint folder that differ from (or are missing against) its manifest; {} without one."""
    folder = Path(folder)
    try:
        files = json.loads((folder / CHECKPOINT_MANIFEST).read_text())["files"]
    except FileNotFoundError:
        return {}
    except (OSError, ValueError, KeyError, UnicodeDecodeError) as e:
        return {folder / CHECKPOINT_MANIFEST: f"unreadable ({e})"}
    bad = {}
    for rel, digest in files.items():
        p = folder / rel
        if not p.is_file():
            bad[p] = "missing"
        elif file_sha256(p) != digest:
            bad[p] = "its bytes differ from the sha256 recorded when the checkpoint was written"
    return bad
