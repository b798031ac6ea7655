"""Failures a user can fix: each message names the file or flag, what is wrong with it and what to do.

The CLIs print these as one line (`reboot_lerobot.cli.entry.run_cli`) instead of a traceback, because the
message already holds everything the user needs; a bug (any other exception) still shows its traceback.
"""

from __future__ import annotations

import errno
import shutil
from pathlib import Path


class UserError(Exception):
    """Base of the failures whose message is the whole story (file or flag, cause, fix)."""


class BadValueError(UserError, ValueError):
    """A flag or config field outside its allowed range (raised by `checks.require`)."""


class WriterBusyError(UserError, RuntimeError):
    """Another live process writes the folder (`data.writer_lock`)."""


class DamagedFileError(UserError, ValueError):
    """A file this toolkit reads is unreadable: cut short, overwritten, or not what its name says."""

    def __init__(self, path: str | Path, cause: str, fix: str):
        self.path, self.cause, self.fix = Path(path), cause, fix
        super().__init__(f"{path} is damaged ({cause}); {fix}")


class NoSpaceError(UserError, OSError):
    """The disk filled up while writing; what was sealed before stays intact."""

    def __init__(self, path: str | Path, what: str, need_bytes: int | None = None, kept: str = "",
                 rerun: str = "rerun the same command"):
        self.path = Path(path)
        free = _free_bytes(self.path)
        need = f", about {_mb(need_bytes)} needed" if need_bytes else ""
        have = f" ({_mb(free)} free{need})" if free is not None else need
        kept = f"; {kept}" if kept else ""
        super().__init__(
            errno.ENOSPC,
            f"no space left on {path}{have} while {what}{kept}; free some space (or move "
            f"the folder to a larger disk) and {rerun}",
        )

    def __str__(self) -> str:
        return str(self.strerror)


def _mb(n: int | None) -> str:
    return "?" if n is None else f"{n / 1e6:.1f} MB"


def _free_bytes(path: Path) -> int | None:
    for p in (path, *path.parents):
        if p.exists():
            try:
                return shutil.disk_usage(p).free
            except OSError:
                return None
    return None


def no_space_in(exc: BaseException | None) -> bool:
    """Whether ENOSPC (or a quota's EDQUOT) is anywhere in an exception's chain of causes."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if "No space left on device" in str(exc):  # pyarrow and PIL sometimes keep only the text
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def disk_full(path: str | Path, need_bytes: int | None) -> bool:
    """Whether the disk under `path` has less room than `need_bytes` (for writers, such as torch's zip writer,
    whose error on a full disk does not say ENOSPC)."""
    free = _free_bytes(Path(path))
    return free is not None and need_bytes is not None and free < need_bytes


__all__ = ["BadValueError", "DamagedFileError", "NoSpaceError", "UserError", "WriterBusyError", "disk_full",
           "no_space_in"]
