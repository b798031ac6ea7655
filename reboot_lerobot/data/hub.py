"""Push a dataset with its REBOOT card to the Hub, in LeRobot v3's packed layout, as one commit.

How it differs from ``LeRobotDataset.push_to_hub`` (and why):
- the per-episode files of the writer are packed into LeRobot v3 shards in a staging copy, read back with
  stock LeRobot, and only then uploaded (``pack.py``); the local folder is only read, never changed;
- data, metadata and the REBOOT card go up in **one** commit, and ``v3.0`` tags that commit, so the revision
  every LeRobot loader fetches holds the REBOOT card (LeRobot tags after its own plain card; a second card
  push would land after the tag);
- a push to a branch leaves ``main``'s ``v3.0`` tag alone (LeRobot moves the tag onto the branch);
- files of an earlier push that the new layout no longer has are removed in the same commit, so a repacked
  dataset never shows old rows twice;
- every Hub failure is one ``HubDatasetError`` naming the dataset, the revision and the fix.
"""

from __future__ import annotations

import logging
import tempfile
from contextlib import suppress
from pathlib import Path

from reboot_lerobot.data.cards import LICENSE, build_card
from reboot_lerobot.data.hub_errors import (
    HubDatasetError,
    HubOfflineError,
    endpoint,
    explain,
    hub_offline,
    is_hub_failure,
)
from reboot_lerobot.data.meta import read_reboot_meta
from reboot_lerobot.data.pack import pack_dataset, verify_packed
from reboot_lerobot.errors import BadValueError, WriterBusyError

__all__ = ["HubDatasetError", "HubOfflineError", "hub_offline", "push_dataset"]

log = logging.getLogger(__name__)
_UPLOADED = ("data/**", "meta/**", "videos/**")  # what a push owns on the Hub (old files there are replaced)


def _checked(root: Path, repo_id: str | None) -> str:
    if not (root / "meta" / "info.json").exists():
        raise BadValueError(
            f"--root={root} is not a LeRobot dataset (no meta/info.json); pass the dataset root, "
            "e.g. --root=outputs/reset_demos"
        )
    repo_id = repo_id or read_reboot_meta(root).get("repo_id")
    if not repo_id or repo_id.startswith("local/") or repo_id.count("/") != 1:
        raise BadValueError(f"repo_id={repo_id!r}: pass --repo_id=<hub user or org>/<name> to push, "
                            "e.g. --repo_id=alice/reboot_reset_demos")
    return repo_id


def _refuse_if_being_written(root: Path) -> None:
    """A live writer's open episode would be missing or half-read; probe its lock read-only (root
    unchanged)."""
    import fcntl

    from reboot_lerobot.data.writer_lock import LOCK_NAME

    lock = root / LOCK_NAME
    if not lock.is_file():
        return
    with open(lock) as f:
        try:
            fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = lock.read_text(errors="replace").strip() or "pid unknown"
            raise WriterBusyError(
                f"{root} is being written ({holder}); push it after that writer closes"
            ) from None
        except OSError:
            return  # no flock on this filesystem: nothing to probe
        fcntl.flock(f, fcntl.LOCK_UN)


def _refuse_if_unfinished_or_damaged(root: Path) -> None:
    """What a killed writer left (an open episode) or damage (a checksum mismatch, an unreadable file) is not
    uploaded; the check reads only, the local folder stays as it is."""
    from reboot_lerobot.data.repair import FLAG, DamagedDatasetError, _describe, _scan

    scan = _scan(root)
    if scan.open_rows or scan.open_files:
        raise DamagedDatasetError(
            f"{root} holds the unfinished episode of a killed writer; nothing was pushed. "
            "Open it once with its writer (its next run drops that episode), or run "
            f"python -m reboot_lerobot.data.repair {root}, then push again"
        )
    if scan.damaged_rows or scan.damaged_files:
        raise DamagedDatasetError(
            f"{root} holds damage; nothing was pushed:\n  - {_describe(root, scan)}\n"
            f"Set it aside with {FLAG}, or restore the files from a backup, then push again"
        )


def push_dataset(root: str | Path, repo_id: str | None = None, private: bool | None = None,
                 branch: str | None = None, tags: list[str] | None = None, push_videos: bool = True,
                 license: str = LICENSE, staging_dir: str | Path | None = None) -> str:
    """Upload the dataset at ``root`` to ``repo_id`` (packed, with its card); returns the dataset's URL.

    ``branch=None`` pushes to ``main`` and moves ``v3.0`` onto the new commit; another branch is created from
    ``main`` if needed and gets no tag (load it with ``revision=<branch>``). ``staging_dir`` holds the packed
    copy while it uploads (default: the system temp folder; it needs about the dataset's size).
    """
    from huggingface_hub import HfApi
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION

    root = Path(root)
    repo_id = _checked(root, repo_id)
    _refuse_if_being_written(root)
    _refuse_if_unfinished_or_damaged(root)
    rev = branch or "main"
    if hub_offline():
        raise HubOfflineError(
            f"cannot push dataset {repo_id!r} (revision {rev!r}) from {root}: the Hub is offline "
            "(HF_HUB_OFFLINE is set). Unset HF_HUB_OFFLINE and log in (`hf auth login`), then "
            "rerun; the local copy is unchanged"
        )
    card = build_card(root, repo_id=repo_id, tags=tags, license=license)
    with tempfile.TemporaryDirectory(prefix="reboot-push-", dir=staging_dir) as tmp:
        staged = Path(tmp) / "dataset"
        report = pack_dataset(root, staged)
        verify_packed(root, staged, repo_id)
        card.save(str(staged / "README.md"))
        log.info("packed %s: %d episodes in %d files (from %d)", root, report.episodes, report.packed_files,
                 report.source_files)
        try:
            api = HfApi()
            api.create_repo(repo_id, repo_type="dataset", private=private, exist_ok=True)
            if rev != "main":
                api.create_branch(repo_id, branch=rev, repo_type="dataset", exist_ok=True)
            commit = api.upload_folder(
                repo_id=repo_id, folder_path=staged, repo_type="dataset", revision=rev,
                ignore_patterns=None if push_videos else ["videos/**"],
                delete_patterns=[p for p in _UPLOADED if push_videos or not p.startswith("videos")],
                commit_message=f"REBOOT dataset: {report.episodes} episodes, {report.frames} frames")
            if rev == "main":
                from huggingface_hub.errors import RevisionNotFoundError

                with suppress(RevisionNotFoundError):
                    api.delete_tag(repo_id, tag=CODEBASE_VERSION, repo_type="dataset")
                api.create_tag(repo_id, tag=CODEBASE_VERSION, revision=commit.oid, repo_type="dataset")
        except Exception as exc:
            if is_hub_failure(exc):
                raise explain(exc, repo_id, rev, doing="push") from exc
            raise
    url = f"{endpoint()}/datasets/{repo_id}" + (f"/tree/{rev}" if rev != "main" else "")
    log.info("pushed %s to %s (commit %s)", root, url, commit.oid)
    return url
