"""How every `reboot-*` command ends on a failure the user can fix: one line on stderr, then exit 2 (a bad
flag) or 1 (a file, the disk, another writer).

Without it the last line of a bad flag is draccus's `ParsingError: Couldn't instantiate class ...`, with the
real message two lines above inside a traceback; the `UserError` family (`reboot_lerobot.errors`) already
names the file or flag, the cause and the fix, so a traceback only hides it. argparse's own refusals (an
unknown flag, a missing field, a value draccus cannot decode) print the whole usage block first; they become
the same one line, naming the flag as `--a.b`, followed by the command's example (`commands.COMMANDS`). Any
other exception is a bug and keeps its traceback. `REBOOT_TRACEBACK=1` shows the traceback of refused runs
too.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from draccus.utils import DecodingError, ParsingError

from reboot_lerobot.cli.commands import COMMANDS
from reboot_lerobot.errors import BadValueError, UserError


class ArgumentError(Exception):
    """argparse's `parser.error(message)`, raised instead of printing the usage block and exiting."""


@contextmanager
def _argparse_raises() -> Iterator[None]:
    def error(self: argparse.ArgumentParser, message: str) -> None:
        raise ArgumentError(message)

    original = argparse.ArgumentParser.error
    argparse.ArgumentParser.error = error  # type: ignore[method-assign]
    try:
        yield
    finally:
        argparse.ArgumentParser.error = original  # type: ignore[method-assign]


def _flag_message(message: str) -> str:
    """draccus's wording with flags as they are typed: "`steps`: Couldn't parse 'abc' ..." -> "--steps:
    ..."."""
    message = re.sub(r"^`([\w.\[\]]+)`: ", r"--\1: ", message.strip())
    missing = re.search(r"(?:(--[\w.]+): )?Missing required field\(s\) (.+) for \w+$", message)
    if missing:
        prefix = (missing.group(1) or "--").rstrip(":") + ("." if missing.group(1) else "")
        names = [f"{prefix}{n}" for n in re.findall(r"`(\w+)`", missing.group(2))]
        return f"missing {', '.join(names)}"
    return message


def _choice_message(message: str) -> str:
    """draccus's "Expected a dict with a 'type' key for <class '...RobotConfig'>, got {'seed': 1.5}" names no
    flag: find it on the command line (`--robot.seed=1.5` -> `--robot`) and say which flag is missing."""
    found = re.match(r"Expected a dict with a 'type' key for <class '[\w.]*\.(\w+)'>, got \{'(\w+)'", message)
    if not found:
        return message
    kind, key = found.groups()
    flags = [m.group(1) for a in sys.argv[1:] if (m := re.match(rf"--([\w.]+)\.{key}(=|$)", a))]
    field = flags[0] if flags else "<field>"
    return f"--{field}.{key} needs --{field}.type too (a {kind} is chosen by its type)"


def _with_example(prog: str, message: str) -> str:
    command = COMMANDS.get(prog)
    return f"{message} (e.g. {command.example})" if command else message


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
    """Call a command's body (`draccus.wrap`ped or `run(draccus.parse(...))`) and turn refusals into one
    line."""
    prog = prog or Path(sys.argv[0]).name
    try:
        with _argparse_raises():
            return fn()
    except ArgumentError as exc:
        raise _refuse(prog, exc, _with_example(prog, _flag_message(str(exc))), 2) from None
    except DecodingError as exc:  # a value of the wrong kind: "`steps`: Couldn't parse 'abc' into an int"
        raise _refuse(prog, exc, _with_example(prog, _flag_message(str(exc))), 2) from None
    except ParsingError as exc:  # a config's __post_init__ refused a value; its message names the field
        cause = _config_cause(exc)
        raise _refuse(prog, exc, _with_example(prog, _choice_message(str(cause) or str(exc))), 2) from None
    except UserError as exc:
        raise _refuse(prog, exc, str(exc), 2 if isinstance(exc, BadValueError) else 1) from None


__all__ = ["run_cli"]
