"""Benchmark of the simulated hand: 10 Hz control steps per second, physics only and with both cameras.

A control step = random-walk finger targets + 50 x 2 ms physics steps (+ one frame from each camera), the
in-hand phase with the object in the palm. Each figure is the median of 3 repeats in one process. The headline
figures count control steps per CPU-second of this (single-threaded: LP_NUM_THREADS=0 renders in the calling
thread) process, i.e. one core's throughput even when other sessions load the machine; wall-clock rates are
reported too.
The last line printed is one JSON object:
    {"physics_steps_per_s": .., "render_steps_per_s": {"64": .., "84": .., "128": ..}, ...}
Other sessions may share the cores: the load average before and after is printed and recorded.

    python scripts/bench_sim.py [--steps 300] [--render-steps 150] [--object three_prong]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np
from tqdm import tqdm

import reboot_lerobot  # noqa: F401  (headless GL defaults before mujoco loads)
from reboot_lerobot.sim.simulator import JOINT_LOWER, JOINT_UPPER, HandSimulator


def _run(sim: HandSimulator, steps: int, render: bool, seed: int) -> tuple[float, float]:
    """(control steps per wall second, control steps per CPU second of this process)."""
    rng = np.random.default_rng(seed)
    sim.reset_in_palm(rng)
    q = sim.joint_positions()
    if render:  # warm-up: renderer creation and the first frames (shader compilation)
        for _ in range(3):
            sim.render("overhead"), sim.render("palm")
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(steps):
        q = np.clip(q + rng.normal(0.0, 0.15, q.shape), JOINT_LOWER, JOINT_UPPER)
        sim.set_joint_targets(q)
        sim.step()
        if render:
            sim.render("overhead")
            sim.render("palm")
        if sim.object_dropped() and i < steps - 1:
            sim.reset_in_palm(rng)
    return steps / (time.perf_counter() - t0), steps / max(time.process_time() - c0, 1e-9)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300, help="control steps per physics-only repeat")
    ap.add_argument("--render-steps", type=int, default=150, help="control steps per rendering repeat")
    ap.add_argument("--object", default="three_prong")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    load_before = os.getloadavg()
    sizes: list[int | None] = [None, 64, 84, 128]  # None = physics only
    results: dict[str, list[float]] = {}  # per CPU second (one core's work; robust to other sessions' load)
    wall: dict[str, list[float]] = {}
    bar = tqdm(total=len(sizes) * args.repeats, desc="bench_sim", unit="run")
    for size in sizes:
        key = "physics" if size is None else str(size)
        sim = HandSimulator(args.object, image_size=size or 64, render=size is not None, seed=0)
        for r in range(args.repeats):
            n = args.steps if size is None else args.render_steps
            w, c = _run(sim, n, render=size is not None, seed=r)
            wall.setdefault(key, []).append(w)
            results.setdefault(key, []).append(c)
            bar.update()
        sim.close()
    bar.close()
    load_after = os.getloadavg()

    med = {k: statistics.median(v) for k, v in results.items()}
    med_wall = {k: statistics.median(v) for k, v in wall.items()}
    for k, v in results.items():
        label = "physics only" if k == "physics" else f"2 cameras {k}x{k}"
        print(
            f"{label:>18}: {med[k]:7.1f} control steps per CPU-second (repeats "
            f"{', '.join(f'{x:.1f}' for x in v)}),"
            f" {med_wall[k]:7.1f} per wall-second"
        )
    print(
        f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f} (1 min), {os.cpu_count()} "
        "CPUs; "
        f"MUJOCO_GL={os.environ.get('MUJOCO_GL')} LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS')}"
    )
    print(json.dumps({
        "physics_steps_per_s": round(med["physics"], 1),
        "render_steps_per_s": {s: round(med[s], 1) for s in ("64", "84", "128")},
        "unit": "control steps per CPU-second of one single-threaded process",
        "wall_steps_per_s": {k: round(v, 1) for k, v in med_wall.items()},
        "repeats": {k: [round(x, 1) for x in v] for k, v in results.items()},
        "loadavg_1min_before_after": [round(load_before[0], 2), round(load_after[0], 2)],
    }))


if __name__ == "__main__":
    main()
