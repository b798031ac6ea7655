"""Download a Hub dataset the way stock LeRobot does: same revision rule, same cache, one clear error.

``revision=None`` means LeRobot's codebase version (``v3.0``); a version name is resolved with LeRobot's own
``get_safe_version`` (the newest compatible ``v3.x`` tag or branch); a branch, tag or commit id is used as
given. Files go to ``HF_LEROBOT_HUB_CACHE``, where ``LeRobotDataset(repo_id)`` looks too, so one download
serves both. Offline (``HF_HUB_OFFLINE=1``) or with the Hub unreachable, the cache answers for the requested
name.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from reboot_lerobot.data.hub_errors import HubDatasetError, explain, hub_offline, is_hub_failure

log = logging.getLogger(__name__)


def _untagged(repo_id: str, revision: str) -> HubDatasetError:
    return HubDatasetError(
        f"cannot load dataset {repo_id!r} (revision {revision!r}): the repo has no LeRobot version tag "
        "(v3.x), "
        f"so it was not pushed by LeRobot's push_to_hub or reboot-push. Stock LeRobot refuses it too. Pass "
        f"revision='main' to read the head of main as it is, or tag the commit that holds a v3.0 dataset: "
        f"HfApi().create_tag({repo_id!r}, tag='v3.0', repo_type='dataset')"
    )


def resolve_revision(repo_id: str, revision: str | None = None, token: str | bool | None = None) -> str:
    """The revision LeRobot would download for ``revision`` (see the module docstring)."""
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION
    from lerobot.datasets.utils import CompatibilityError, get_safe_version, is_valid_version

    rev = revision or CODEBASE_VERSION
    if not is_valid_version(rev) or hub_offline():
        return rev
    try:
        return get_safe_version(repo_id, rev, token=token)
    except CompatibilityError as exc:
        raise HubDatasetError(
            f"cannot load dataset {repo_id!r} (revision {rev!r}): {' '.join(str(exc).split())}"
        ) from exc
    except Exception as exc:
        # LeRobot's MISSING_VERSION_TAG_MESSAGE
        if type(exc) is RuntimeError and "must be tagged" in str(exc):
            raise _untagged(repo_id, rev) from exc
        if not is_hub_failure(exc):
            raise
        from huggingface_hub.errors import HfHubHTTPError

        if isinstance(exc, HfHubHTTPError):
            raise explain(exc, repo_id, rev) from exc
        log.warning("dataset %s: the Hub cannot be reached (%s); using the cached %s", repo_id,
                    type(exc).__name__, rev)
        return rev  # unreachable: the cache may hold this revision


def _check_format(path: Path, repo_id: str, revision: str) -> None:
    info_path = path / "meta" / "info.json"
    if not info_path.is_file():
        raise HubDatasetError(
            f"dataset {repo_id!r} (revision {revision!r}) has no meta/info.json: it is not a "
            "LeRobot dataset; check the repo id and revision"
        )
    version = str(json.loads(info_path.read_text()).get("codebase_version", "?"))
    if not version.startswith("v3."):
        raise HubDatasetError(
            f"dataset {repo_id!r} (revision {revision!r}) is in LeRobot format {version}; this "
            "toolkit reads v3.x. Convert it with `python -m "
            "lerobot.scripts.convert_dataset_v21_to_v30 --repo-id=...` or pick a v3 revision"
        )


def download_dataset(repo_id: str, revision: str | None = None, token: str | bool | None = None,
                     allow_patterns: list[str] | None = None) -> Path:
    """The local snapshot of Hub dataset ``repo_id`` (downloaded, or from the cache); raises
    ``HubDatasetError``."""
    from huggingface_hub import snapshot_download
    from lerobot.utils.constants import HF_LEROBOT_HUB_CACHE

    from reboot_lerobot.progress import quiet_library_bars

    quiet_library_bars()
    rev = resolve_revision(repo_id, revision, token)
    try:
        path = Path(
            snapshot_download(
                repo_id,
                repo_type="dataset",
                revision=rev,
                cache_dir=HF_LEROBOT_HUB_CACHE,
                local_files_only=hub_offline(),
                token=token,
                allow_patterns=allow_patterns,
            )
        )
    except Exception as exc:
        if is_hub_failure(exc):
            raise explain(exc, repo_id, rev, local_fix="or pass a local root") from exc
        raise
    _check_format(path, repo_id, rev)
    return path
