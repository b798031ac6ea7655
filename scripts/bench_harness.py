#!/usr/bin/env python
"""Benchmark: the experiment harness on a local Ray against a plain process pool, for the two-run CPU case.

Both schedule the same two in-hand runs (sim twin, state + ground-truth reward, 1 torch thread each) side by
side on this machine; the pool is what the harness used before Ray (spawned processes). Reports each
wall-clock, Ray's start-up alone, and the overhead, alternating the order over `--rounds` so that other load
hits both.

    python scripts/bench_harness.py [--steps 300] [--rounds 2]

The last line is the JSON summary.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import shutil
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from reboot_lerobot.loop.harness import Arm, run_arms, train_to_done  # noqa: E402
from reboot_lerobot.loop.scales import SimScale, sim_train_config  # noqa: E402

TASK = "three_prong_pose_a"


def _config(seed: int, out: Path, steps: int):
    scale = SimScale(episode_steps=40, start_steps=100, eval_every=steps, eval_episodes=2)
    scale.policy.batch_size = 64
    cfg = sim_train_config(scale, TASK, out, seed, steps, freeze_at_end=False)
    cfg.torch_threads = 1
    return cfg


def with_pool(root: Path, steps: int) -> float:
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2, mp_context=mp.get_context("spawn")) as pool:
        list(pool.map(train_to_done, [_config(s, root / f"seed{s}", steps) for s in (0, 1)]))
    return time.perf_counter() - t0


def with_ray(root: Path, steps: int) -> tuple[float, float]:
    import ray

    t0 = time.perf_counter()
    ray.init(address="local", num_cpus=os.cpu_count() or 1, include_dashboard=False, log_to_driver=False,
             configure_logging=False)
    started = time.perf_counter() - t0
    arm = Arm("run", lambda seed, out: _config(seed, out, steps))
    run_arms([(arm, 0), (arm, 1)], root, jobs=2)
    ray.shutdown()
    return time.perf_counter() - t0, started


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args()
    pool_s, ray_s, start_s = [], [], []
    for r in range(args.rounds):
        for backend in (("pool", "ray") if r % 2 == 0 else ("ray", "pool")):
            root = Path(tempfile.mkdtemp(prefix=f"bench-harness-{backend}-"))
            if backend == "pool":
                pool_s.append(with_pool(root, args.steps))
            else:
                total, started = with_ray(root, args.steps)
                ray_s.append(total)
                start_s.append(started)
            shutil.rmtree(root)
            print(f"round {r} {backend}: {(pool_s if backend == 'pool' else ray_s)[-1]:.1f} s", flush=True)
    pool, ray_total, start = (statistics.median(v) for v in (pool_s, ray_s, start_s))
    print(f"two {args.steps}-step runs side by side: process pool {pool:.1f} s, Ray {ray_total:.1f} s "
          f"(of which Ray start-up {start:.1f} s); overhead {ray_total - pool:+.1f} s")
    print(json.dumps({"steps_per_run": args.steps, "pool_s": pool, "ray_s": ray_total, "ray_startup_s": start,
                      "overhead_s": ray_total - pool, "cpus": os.cpu_count(),
                      "loadavg": [round(x, 2) for x in os.getloadavg()]}))


if __name__ == "__main__":
    main()
