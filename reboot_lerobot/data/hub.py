"""Push a dataset with its rendered card; fail at once, leaving the local copy untouched, when offline."""

from __future__ import annotations

import logging
import os
from pathlib import Path

from reboot_lerobot.data.cards import build_card
from reboot_lerobot.data.meta import read_reboot_meta

log = logging.getLogger(__name__)


class HubOfflineError(RuntimeError):
    """The Hub cannot be reached (offline mode or no network); nothing was changed locally."""


def hub_offline() -> bool:
    from huggingface_hub import constants

    return bool(constants.HF_HUB_OFFLINE) or os.environ.get("HF_HUB_OFFLINE", "0") not in ("0", "", "false")


def push_dataset(root: str | Path, repo_id: str | None = None, private: bool | None = None,
                 branch: str | None = None, tags: list[str] | None = None, push_videos: bool = True) -> str:
    """Upload the dataset at ``root`` to ``repo_id`` with its card; returns the dataset URL.

    The card is rendered in memory and pushed; ``README.md`` in ``root`` is refreshed only after a successful
    upload, so a failed push changes nothing on disk.
    """
    from lerobot.datasets import LeRobotDataset

    root = Path(root)
    if not (root / "meta" / "info.json").exists():
        raise FileNotFoundError(f"{root} is not a LeRobot dataset (no meta/info.json); pass the dataset root")
    repo_id = repo_id or read_reboot_meta(root).get("repo_id")
    if not repo_id or repo_id.startswith("local/"):
        raise ValueError(f"repo_id={repo_id!r}: pass --repo_id=<hub user or org>/<name> to push")
    if hub_offline():
        raise HubOfflineError(f"cannot push {root} to {repo_id}: the Hub is offline (HF_HUB_OFFLINE=1). Unset "
                              "HF_HUB_OFFLINE and log in (`hf auth login`), then rerun; the local copy is unchanged")
    card = build_card(root, repo_id=repo_id, tags=tags)
    ds = LeRobotDataset(repo_id, root=root, video_backend="pyav")
    try:
        ds.push_to_hub(branch=branch, private=private, push_videos=push_videos, tag_version=True,
                       tags=tags, license="apache-2.0")
        card.push_to_hub(repo_id=repo_id, repo_type="dataset", revision=branch)  # ours replaces LeRobot's plain card
    except Exception as exc:  # network, auth, permissions: say what to do, keep the local copy
        from huggingface_hub.errors import HfHubHTTPError, OfflineModeIsEnabled

        if isinstance(exc, OfflineModeIsEnabled | HfHubHTTPError | OSError):
            raise HubOfflineError(f"pushing {root} to {repo_id} failed ({type(exc).__name__}: {exc}); check the "
                                  "network and `hf auth login`; the local copy is unchanged") from exc
        raise
    card.save(str(root / "README.md"))
    url = f"https://huggingface.co/datasets/{repo_id}"
    log.info("pushed %s to %s", root, url)
    return url
