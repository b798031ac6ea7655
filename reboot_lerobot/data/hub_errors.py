"""One clear error for every way the Hub can fail: which dataset, which revision, what went wrong, the fix.

huggingface_hub raises a dozen types (and httpx its own, which are not ``OSError``s); a user of
``reboot-push`` or a prior loader should see one line that names the dataset and says what to do, not a
traceback. The CLIs print ``UserError``s as one line (``cli.entry.run_cli``).
"""

from __future__ import annotations

from reboot_lerobot.errors import UserError


class HubDatasetError(UserError, RuntimeError):
    """A Hub dataset could not be read or written; the message names it, its revision and the fix."""


class DatasetNotCachedError(HubDatasetError, FileNotFoundError):
    """The dataset is neither local nor in the Hub cache, and the Hub cannot be asked (offline or
    unreachable)."""


class HubOfflineError(HubDatasetError):
    """A push while the Hub is unreachable or offline; nothing was changed, locally or on the Hub."""


def hub_offline() -> bool:
    """Offline mode as huggingface_hub itself reads it (``HF_HUB_OFFLINE``, parsed once at its import).

    One reading for the whole toolkit: ``HF_HUB_OFFLINE=1/true/yes/on`` is offline, ``0``/``false``/unset is
    online, exactly when huggingface_hub refuses or allows requests.
    """
    from huggingface_hub import constants

    return constants.is_offline_mode()


def endpoint() -> str:
    from huggingface_hub import constants

    return constants.ENDPOINT


def _http_status(exc: BaseException) -> int | None:
    response = getattr(exc, "response", None)
    return getattr(response, "status_code", None)


def _unreachable(exc: BaseException) -> bool:
    import httpx

    return isinstance(exc, httpx.TransportError | ConnectionError | TimeoutError)


def _network_cause(exc: BaseException | None) -> BaseException | None:
    """The connection error under huggingface_hub's wrappers (its text is the useful part)."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if _unreachable(exc):
            return exc
        exc = exc.__cause__ or exc.__context__
    return None


def explain(exc: BaseException, what: str, revision: str | None, doing: str = "load",
            local_fix: str = "or pass root=<local folder>") -> HubDatasetError:
    """The ``HubDatasetError`` for ``exc``, raised while ``doing`` (load/push) dataset ``what`` at
    ``revision``."""
    from huggingface_hub.errors import (
        GatedRepoError,
        HfHubHTTPError,
        LocalEntryNotFoundError,
        OfflineModeIsEnabled,
        RepositoryNotFoundError,
        RevisionNotFoundError,
    )

    rev = revision or "main"
    head = f"cannot {doing} dataset {what!r} (revision {rev!r})"
    cause = f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}"
    if isinstance(exc, HubDatasetError):
        return exc
    if isinstance(exc, OfflineModeIsEnabled) or (isinstance(exc, LocalEntryNotFoundError) and hub_offline()):
        if doing == "push":
            return HubOfflineError(
                f"{head}: the Hub is offline (HF_HUB_OFFLINE is set). Unset HF_HUB_OFFLINE and "
                "log in (`hf auth login`), then rerun; the local copy is unchanged"
            )
        return DatasetNotCachedError(
            f"{head}: it is not in the Hub cache and HF_HUB_OFFLINE is set. Download it "
            f"once online (unset HF_HUB_OFFLINE), {local_fix}"
        )
    if _unreachable(exc) or isinstance(exc, LocalEntryNotFoundError):
        net = _network_cause(exc)
        why = f" ({type(net).__name__}: {net})" if net is not None else ""
        if doing == "push":
            return HubOfflineError(
                f"{head}: the Hub at {endpoint()} cannot be reached{why}. Check the network (and "
                "HF_ENDPOINT), then rerun; the local copy is unchanged"
            )
        return DatasetNotCachedError(
            f"{head}: the Hub at {endpoint()} cannot be reached{why} and the Hub cache "
            f"has no copy of this revision. Check the network (and HF_ENDPOINT), then "
            f"rerun, {local_fix}"
        )
    if isinstance(exc, RevisionNotFoundError):
        return HubDatasetError(f"{head}: the repo has no such branch, tag or commit. List its refs with "
                               f"HfApi().list_repo_refs({what!r}, repo_type='dataset') and pass "
                               "one of them as revision")
    if isinstance(exc, GatedRepoError):
        return HubDatasetError(f"{head}: the repo is gated; request access on its Hub page, then log in "
                               "(`hf auth login` or HF_TOKEN)")
    if isinstance(exc, RepositoryNotFoundError):
        return HubDatasetError(f"{head}: no such dataset repo, or it is private and no token with access was "
                               "sent. Check the repo id; for a private repo log in (`hf auth login`) or set "
                               "HF_TOKEN to a token that can read it")
    if isinstance(exc, HfHubHTTPError):
        status = _http_status(exc)
        if status == 401:
            return HubDatasetError(
                f"{head}: the Hub refused the token (401). Log in again (`hf auth login`) or "
                "set HF_TOKEN to a valid token"
            )
        if status == 403:
            return HubDatasetError(
                f"{head}: the token has no {'write' if doing == 'push' else 'read'} access "
                f"(403). Use a token with that right on {what.split('/')[0]!r}"
            )
        return HubDatasetError(f"{head}: the Hub answered {status} ({cause}); retry later")
    return HubDatasetError(f"{head}: {cause}")


def is_hub_failure(exc: BaseException) -> bool:
    """Whether ``exc`` comes from talking to the Hub (and so should be ``explain``ed, not shown raw)."""
    from huggingface_hub.errors import HfHubHTTPError, LocalEntryNotFoundError, OfflineModeIsEnabled

    return isinstance(exc, HfHubHTTPError | LocalEntryNotFoundError | OfflineModeIsEnabled) or _unreachable(
        exc
    )
