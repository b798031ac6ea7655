"""Process-wide CPU tuning for a training process: speed only, never a result.

The learner (`learner/rlpd.py`) runs the same arithmetic without any of this; what builds a learner for a long
run (the `reboot-*` entry points, the experiment harness, the schedule probes, the benches) calls
`tune_for_training` first, with the run's torch thread count, device and compile flag. Three knobs, each
process-wide:

- **torch threads**: the run's intra-op thread count, set here so that inductor's pin below reads it.
- **Inductor's CPU thread count.** Inductor writes the ambient `torch.get_num_threads()` into its generated
  C++ (`#pragma omp parallel num_threads(N)`) but torch 2.11 leaves that count out of its on-disk FX-graph
  cache key (pytorch/pytorch#167463, #160812). A 1-thread run could then load kernels a 2-thread run compiled
  earlier and start two OpenMP threads per kernel: two such runs side by side put four spinning threads on two
  cores (3.7-8.4 env steps/s together against 38.7 pinned on the 2-vCPU CI box,
  `scripts/bench_inductor_threads.py`). An explicit `cpp.threads` is part of the cache key, so pinning it keys
  each entry on its own count.
- **glibc keeping freed memory.** PyTorch's CPU allocator is plain `malloc`; an update frees and reallocates
  dozens of 0.1-3 MB activations, which glibc serves with fresh `mmap`s and trims back to the kernel, so every
  update touches thousands of new pages (about 10^4 minor faults and 24 ms of kernel time per RLPD update on
  the CI box, docs/rlpd.md). Raising the mmap and trim thresholds recycles them within the heap (the remedy
  PyTorch's CPU performance guide reaches with jemalloc/tcmalloc).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

import torch

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD = 32 * 1024 * 1024  # glibc's maximum on 64-bit
_TRIM_THRESHOLD = 512 * 1024 * 1024
_kept = False


def tune_for_training(threads: int | None = None, device: str | None = "cpu", compiled: bool = False) -> None:
    """Set `threads` torch threads (None: leave torch's count); on the CPU keep freed memory and, for a
    compiled learner, pin inductor's kernels to the thread count. Call it before the learner is built."""
    if threads:
        torch.set_num_threads(threads)
    if torch.device(device or "cpu").type != "cpu":
        return
    keep_freed_memory()
    if compiled:
        pin_inductor_cpu_threads()


def keep_freed_memory() -> bool:
    """Set glibc's malloc thresholds once; True when they are in effect (a no-op off glibc)."""
    global _kept
    if _kept or not sys.platform.startswith("linux"):
        return _kept
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl or another libc: nothing to tune
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    _kept = (bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD))
             and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD)))
    return _kept


def pin_inductor_cpu_threads() -> int:
    """Set inductor's `cpp.threads` to this process's torch thread count (after `torch.set_num_threads`,
    before the first compiled call); returns the count. A later `torch.set_num_threads` makes dynamo
    recompile, but with this count until it is pinned again (tune again after changing threads)."""
    import torch._inductor.config as inductor_config

    threads = torch.get_num_threads()
    inductor_config.cpp.threads = threads
    return threads
