"""Named places where a crash test kills the process for real: `REBOOT_KILL_AT=<name>[:<n>]` sends SIGKILL to
this process the n-th time (default the first) it reaches `kill_point(<name>)`.

A kill at a random moment mostly lands in the long, harmless stretches (acting, learning); these points put it
inside the short windows that matter (saving an episode, finalising, between a checkpoint's renames), so
`tests/test_kill_resume.py` can prove that a resume after each of them loses and repeats nothing. Unset, a
point costs one dictionary lookup.
"""

from __future__ import annotations

import os
import signal

ENV = "REBOOT_KILL_AT"
_hits: dict[str, int] = {}


def kill_point(name: str) -> None:
    spec = os.environ.get(ENV)
    if not spec:
        return
    target, _, nth = spec.partition(":")
    if name != target:
        return
    _hits[name] = _hits.get(name, 0) + 1
    if _hits[name] >= int(nth or 1):
        os.kill(os.getpid(), signal.SIGKILL)


def run_with_kill_point(spec: str, fn, *args) -> None:
    """Run `fn(*args)` with `REBOOT_KILL_AT=spec` (a crash test's child process: forked, so no re-import)."""
    os.environ[ENV] = spec
    fn(*args)
