"""One writer per folder: an `flock` on `<folder>/.reboot-writer.lock`, held for the writer's whole life.

Two processes appending to one dataset root or run folder interleave their files and metadata rows, and each
"repairs" what the other is still writing. `flock` rather than a pid file because the kernel drops the lock
when its holder dies, however it dies (SIGKILL, OOM, power loss), so a lock file a dead process left behind is
never an obstacle; the file's text (pid, command line, start time) only serves the message a second writer
gets.

Re-entrant within a process (a trainer holds its run folder and, through its dataset writer, the replay root;
the end-of-run freeze takes the replay root again). A forked child does not inherit the lock. Acquiring,
releasing and `set_aside` also hold a short `flock` on the parent folder, so a writer that lets LeRobot create
the folder afresh (it needs a folder that does not exist) is never overtaken. The lock is advisory: it stops
this toolkit's writers (and anything else that takes it), not a plain `cp` or `rm`; on NFS, flock may only be
local to one client.
"""

from __future__ import annotations

import errno
import fcntl
import logging
import os
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from reboot_lerobot.errors import WriterBusyError

log = logging.getLogger(__name__)
_NO_FLOCK = (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS)
LOCK_NAME = ".reboot-writer.lock"
# the lock file's name beside the folder while a library recreates the folder
_ASIDE = ".reboot-writer-aside-"


@dataclass
class _Held:
    fd: int
    count: int
    pid: int
    created: bool  # the folder did not exist: the last release removes it again if nothing was written


_held: dict[str, _Held] = {}
_mutex = threading.RLock()


def _forget_in_child() -> None:
    """A forked child closes its copies, so the lock dies with the process that took it."""
    for held in _held.values():
        try:
            os.close(held.fd)
        except OSError:
            pass
    _held.clear()


os.register_at_fork(after_in_child=_forget_in_child)


@contextmanager
def _parent_guard(folder: Path) -> Iterator[None]:
    """A brief exclusive flock on the parent folder: acquire, release and set_aside never interleave."""
    try:
        fd = os.open(folder.parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    except OSError:  # an unreadable parent: the per-folder lock alone still holds
        yield
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError as e:
            if e.errno not in _NO_FLOCK:
                raise
        yield
    finally:
        os.close(fd)  # closing drops the flock


def _flock_or_warn(fd: int, folder: Path) -> None:
    """Take the flock; where the filesystem has none (some network mounts), say so and go on unlocked."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise
    except OSError as e:
        if e.errno not in _NO_FLOCK:
            raise
        log.warning("%s: this filesystem has no flock (%s); a second writer would not be stopped", folder, e)


def _holder_text() -> str:
    cmd = " ".join(sys.argv)[:300] or sys.executable
    return f"pid {os.getpid()}: {cmd} (since {time.strftime('%Y-%m-%d %H:%M:%S')})\n"


def _read_holder(path: Path) -> str:
    try:
        return path.read_text(errors="replace").strip() or "pid unknown: it has just started"
    except OSError:
        return "pid unknown"


def _clear_stale_aside(folder: Path) -> None:
    """Lock files a writer killed inside `set_aside` left beside the folder (unlocked, so stale)."""
    for p in folder.parent.glob(f".{folder.name}{_ASIDE}*"):
        try:
            fd = os.open(p, os.O_RDWR | os.O_CLOEXEC)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            p.unlink()
        except OSError:
            continue  # held by a live writer inside set_aside: not stale, leave it
        finally:
            os.close(fd)


class WriterLock:
    """The lock on one folder; `release()` (or leaving the `with` block) gives it back, once per acquire."""

    def __init__(self, folder: Path, key: str):
        self.folder = folder
        self._key = key
        self._released = False

    @property
    def path(self) -> Path:
        return self.folder / LOCK_NAME

    def release(self) -> None:
        """Give the lock back; the last release of this process removes the lock file (if the folder still
        holds it) and closes it, which drops the flock."""
        with _mutex:
            if self._released:
                return
            self._released = True
            held = _held.get(self._key)
            if held is None or held.pid != os.getpid():
                return
            held.count -= 1
            if held.count > 0:
                return
            del _held[self._key]
            with _parent_guard(self.folder):
                try:
                    if os.stat(self.path).st_ino == os.fstat(held.fd).st_ino:
                        self.path.unlink()
                    if held.created and not any(self.folder.iterdir()):
                        self.folder.rmdir()
                except OSError:
                    pass
                os.close(held.fd)

    @contextmanager
    def set_aside(self) -> Iterator[None]:
        """Let a library create the folder afresh (LeRobot's `create` refuses an existing one): the folder,
        which must hold nothing but the lock file, is removed; the lock file waits beside it, still locked,
        and goes back in afterwards (into an empty folder if the library failed). No other writer gets in
        meanwhile."""
        with _mutex, _parent_guard(self.folder):
            aside = self.folder.parent / f".{self.folder.name}{_ASIDE}{os.getpid()}"
            os.rename(self.path, aside)
            try:
                self.folder.rmdir()
                yield
            finally:
                self.folder.mkdir(parents=True, exist_ok=True)
                os.rename(aside, self.path)

    def __enter__(self) -> WriterLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def acquire(folder: str | Path, flag: str = "folder") -> WriterLock:
    """Take `folder` (created if missing) for this process, or raise `WriterBusyError` at once naming the live
    holder. `flag` names the option that chose the folder (`--dataset.root`, `--output_dir`) for the fix."""
    folder = Path(folder)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    key = str(folder.resolve())
    with _mutex:
        held = _held.get(key)
        if held is not None and held.pid == os.getpid():
            held.count += 1
            return WriterLock(folder, key)
        with _parent_guard(folder):
            _clear_stale_aside(folder)
            path = folder / LOCK_NAME
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                _flock_or_warn(fd, folder)
                if os.stat(path).st_ino != os.fstat(fd).st_ino:  # removed under us (only without the guard)
                    raise BlockingIOError
            except (BlockingIOError, FileNotFoundError):
                os.close(fd)
                holder = _read_holder(path)
                pid = holder.split(":")[0].removeprefix("pid ")
                stop = f"stop it (kill {pid})" if pid.isdigit() else "stop it"
                raise WriterBusyError(
                    f"{folder} is being written by another process ({holder}); one writer at a "
                    f"time: wait for it to finish, {stop}, or choose another {flag}"
                ) from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, _holder_text().encode(), 0)
            _held[key] = _Held(fd=fd, count=1, pid=os.getpid(), created=created)
    return WriterLock(folder, key)


def only_the_lock(folder: Path) -> bool:
    """Whether `folder` holds nothing but (at most) the lock file."""
    return all(p.name == LOCK_NAME for p in folder.iterdir())


__all__ = ["LOCK_NAME", "WriterLock", "acquire", "only_the_lock"]
