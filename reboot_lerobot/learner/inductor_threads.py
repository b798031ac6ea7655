"""Keep torch.compile's CPU kernels built for the run's torch thread count, even when another run shares the cache.

Inductor writes the ambient `torch.get_num_threads()` into its generated C++ (`#pragma omp parallel num_threads(N)`)
but torch 2.11 leaves that count out of its on-disk FX-graph cache key (pytorch/pytorch#167463, #160812; fixed
upstream in 2026 by keying on it). So on one machine a 1-thread experiment run could load the kernels a 2-thread run
(or `scripts/bench_rlpd.py`) compiled earlier and start two OpenMP threads per kernel: two such runs side by side put
four spinning threads on two cores. Measured on the 2-vCPU CI box, two 1-thread compiled bf16 runs side by side:
3.7-8.4 env steps/s together with a stale cache, 38.7 with the count pinned (`scripts/bench_inductor_threads.py`).
An explicit `cpp.threads` is part of the cache key, so pinning it keys each entry on the count it was built for.
"""

from __future__ import annotations

import torch


def pin_inductor_cpu_threads() -> int:
    """Set inductor's `cpp.threads` to this process's torch thread count (call it after `torch.set_num_threads` and
    before the first compiled call); returns the count. Process-wide, like the thread count itself; a later
    `torch.set_num_threads` makes dynamo recompile, but with this count until it is pinned again (rebuild the
    learner after changing threads)."""
    import torch._inductor.config as inductor_config

    threads = torch.get_num_threads()
    inductor_config.cpp.threads = threads
    return threads
