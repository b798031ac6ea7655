"""How every `reboot-*` command ends on a failure the user can fix: one line on stderr, then exit 2 (a bad flag)
or 1 (a file, the disk, another writer).

Without it the last line of a bad flag is draccus's `ParsingError: Couldn't instantiate class ...`, with the real
message two lines above inside a traceback; the `UserError` family (`reboot_lerobot.errors`) already names the
file or flag, the cause and the fix, so a traceback only hides it. Any other exception is a bug and keeps its
traceback. `REBOOT_TRACEBACK=1` shows the traceback of refused runs too.
"""

from __future__ import annotations

import os
import sys
import traceback
from collections.abc import Callable
from pathlib import Path

from draccus.utils import ParsingError

from reboot_lerobot.errors import BadValueError, UserError


def _config_cause(exc: BaseException) -> BaseException:
    """The error a config's `__post_init__` raised, under draccus's wrappers."""
    while isinstance(exc, ParsingError) and exc.__cause__ is not None:
        exc = exc.__cause__
    return exc


def _refuse(prog: str, exc: BaseException, message: str, code: int) -> SystemExit:
    if os.environ.get("REBOOT_TRACEBACK"):
        traceback.print_exception(exc)
    print(f"{prog}: error: {' '.join(message.split())}", file=sys.stderr, flush=True)
    return SystemExit(code)


def run_cli[T](fn: Callable[[], T], prog: str | None = None) -> T:
    """Call a command's body (`draccus.wrap`ped or `run(draccus.parse(...))`) and turn refusals into one line."""
    prog = prog or Path(sys.argv[0]).name
    try:
        return fn()
    except ParsingError as exc:
        cause = _config_cause(exc)
        raise _refuse(prog, exc, str(cause) or str(exc), 2) from None
    except UserError as exc:
        raise _refuse(prog, exc, str(exc), 2 if isinstance(exc, BadValueError) else 1) from None


__all__ = ["run_cli"]
