"""Keep freed tensor memory in the process on glibc, so the learner's hot loop stops page-faulting.

PyTorch's CPU allocator is plain `malloc`. An update frees and reallocates dozens of 0.1-3 MB activations;
glibc serves blocks that large with fresh `mmap`s (and trims freed heap tops back to the kernel), so every
update touches thousands of new pages (about 10^4 minor faults and 24 ms of kernel time per RLPD update on the
2-core CI box; docs/rlpd.md has the command). Raising the mmap and trim thresholds makes those blocks recycle within the heap (the remedy
PyTorch's CPU performance guide reaches with jemalloc/tcmalloc). Process-wide and idempotent; a no-op elsewhere.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD = 32 * 1024 * 1024  # glibc's maximum on 64-bit
_TRIM_THRESHOLD = 512 * 1024 * 1024
_done = False


def keep_freed_memory() -> bool:
    """Set glibc's malloc thresholds once; True when they are in effect."""
    global _done
    if _done or not sys.platform.startswith("linux"):
        return _done
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl or another libc: nothing to tune
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    _done = bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD))
    return _done
