#!/usr/bin/env python
"""Benchmark: two 1-thread compiled runs side by side after a 2-thread run filled the inductor cache, with and
without pinning inductor's thread count (`reboot_lerobot.learner.machine_tuning`).

Each mode gets a fresh `TORCHINDUCTOR_CACHE_DIR`: first one 2-thread process compiles the state-based in-hand
experiment's loop (one sim step + one compiled bf16 RLPD update per step, `reboot_lerobot.loop.schedule`) and
exits, as a 1x2 run or `bench_rlpd.py` would leave the cache; then two 1-thread processes compile (from that cache)
and are timed together. Unpinned reproduces torch 2.11's stale-cache oversubscription (pytorch/pytorch#167463).

    python scripts/bench_inductor_threads.py [--seconds 20]      # about 4 minutes on 2 cores

Prints one line per mode and a JSON summary.
"""  # noqa: E501

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import tempfile

os.environ.setdefault("HF_HUB_OFFLINE", "1")


def _worker(threads: int, pin: bool, cache_dir: str, conn) -> None:
    """`schedule._worker` (build, compile, then time the loop on request) in a process with its own cache
    folder."""
    os.environ["TORCHINDUCTOR_CACHE_DIR"] = cache_dir  # before torch is imported in this fresh process
    from reboot_lerobot.learner import machine_tuning
    from reboot_lerobot.loop import schedule

    if not pin:
        machine_tuning.pin_inductor_cpu_threads = lambda: threads  # torch 2.11's default behaviour
    schedule._worker(threads, True, True, conn)


def _run(threads: int, jobs: int, pin: bool, cache_dir: str, seconds: float) -> float:
    """Aggregate env steps/s of `jobs` such processes timed together for `seconds`."""
    ctx = mp.get_context("spawn")
    conns, procs = [], []
    for _ in range(jobs):
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_worker, args=(threads, pin, cache_dir, child), daemon=True)
        proc.start()
        conns.append(parent)
        procs.append(proc)
    for c in conns:
        if c.recv() != "ready":
            raise RuntimeError("a benchmark process did not start")
    for c in conns:
        c.send(seconds)
    rate = sum(c.recv() for c in conns)
    for c in conns:
        c.send(None)
    for p in procs:
        p.join(timeout=60)
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=20.0, help="timed seconds of the side-by-side pair")
    args = parser.parse_args()
    summary: dict[str, float] = {}
    for pin in (False, True):
        name = "pinned" if pin else "unpinned"
        with tempfile.TemporaryDirectory(prefix="inductor-cache-") as cache:
            fill = _run(2, 1, pin, cache, 2.0)
            pair = _run(1, 2, pin, cache, args.seconds)
        summary[f"fill_1x2_{name}"] = round(fill, 2)
        summary[f"pair_2x1_{name}"] = round(pair, 2)
        print(
            f"{name:>8}: one 2-thread run filled the cache ({fill:.1f} env steps/s); then two 1-thread runs "
            f"side by side: {pair:.2f} env steps/s together",
            flush=True,
        )
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
