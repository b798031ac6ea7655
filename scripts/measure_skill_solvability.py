"""Is an in-hand task solvable within a horizon, and what do trivial policies score there?

For one task, from the evaluation protocol's starts (the training start distribution: the object resting in
the palm at a uniform yaw, `env.reset(seed=EVAL_SEED_BASE + i)`), runs three policies for `--max-steps` 10 Hz
steps and records the goal angle after every step:
- `lookahead`: the sampling lookahead controller (reboot_lerobot/sim/lookahead.py; privileged, sim only);
- `hold`: the cradle posture, every step;
- `random`: uniformly random joint targets, every step.
A policy's success at horizon H is "within 5 degrees at step H, not dropped", read off the same traces for
every H (the policies are causal), so one run gives the whole success-vs-horizon curve. Writes
<output_dir>/<task>/{results.json,results.md,success_vs_horizon.png,environment.json}; the last line printed
is the JSON summary.

    python scripts/measure_skill_solvability.py --task three_prong_pose_a --episodes 50 --max-steps 200
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

import reboot_lerobot  # noqa: F401  (headless GL defaults before mujoco loads)
from reboot_lerobot.provenance import ENVIRONMENT_FILE, environment_record
from reboot_lerobot.rates import wilson_interval
from reboot_lerobot.sim.horizon import POLICIES, angle_trace
from reboot_lerobot.sim.lookahead import LookaheadParams
from reboot_lerobot.sim.simulator import HandSimulator
from reboot_lerobot.tasks import EVAL_SEED_BASE, SUCCESS_TOL_DEG, TASK_OBJECT, TASKS


def summarise(angles: np.ndarray, horizons: list[int]) -> dict[str, dict]:
    out = {}
    for h in horizons:
        final = angles[:, h - 1]
        ok = int(np.sum(final <= SUCCESS_TOL_DEG))
        kept = np.isfinite(final)
        out[str(h)] = {
            "success_rate": round(ok / len(final), 3),
            "success_95ci": [round(v, 3) for v in wilson_interval(ok, len(final))],
            "mean_final_angle_deg": round(float(final[kept].mean()), 2) if kept.any() else None,
            "drop_rate": round(float(1 - kept.mean()), 3),
        }
    return out


def plot(curves: dict[str, np.ndarray], path: Path, task: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, angles in curves.items():
        rate = (angles <= SUCCESS_TOL_DEG).mean(axis=0)
        ax.plot(np.arange(1, angles.shape[1] + 1), rate, label=name)
    ax.axhline(0.9, color="grey", ls=":", lw=1)
    ax.set(
        xlabel="episode length (10 Hz steps)",
        ylabel=f"success (<= {SUCCESS_TOL_DEG:g} deg at the last step)",
        title=f"{task}: success vs horizon, {next(iter(curves.values())).shape[0]} starts",
        ylim=(0, 1.02),
    )
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", choices=TASKS, required=True)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--max-steps", type=int, default=200)
    ap.add_argument("--candidates", type=int, default=16)
    ap.add_argument("--lookahead", type=int, default=3)
    ap.add_argument(
        "--joint-step",
        type=float,
        default=None,
        help="relative control (rad per step, as --learner.joint_step_rad); default: absolute targets",
    )
    ap.add_argument("--output_dir", type=Path, default=Path("outputs/skill_solvability"))
    args = ap.parse_args()
    for name in ("episodes", "max_steps", "candidates", "lookahead"):
        if getattr(args, name) < (2 if name == "candidates" else 1):
            ap.error(f"--{name.replace('_', '-')}={getattr(args, name)} is too small (episodes, max-steps, "
                     f"lookahead >= 1; candidates >= 2)")
    env = environment_record()  # the commit this measurement starts on, not the one it ends on
    params = LookaheadParams(candidates=args.candidates, lookahead=args.lookahead)
    sim = HandSimulator(TASK_OBJECT[args.task], render=False, seed=0)
    t0, curves, starts = time.time(), {}, []
    try:
        for policy in POLICIES:
            rows = []
            for ep in tqdm(range(args.episodes), desc=f"{args.task} {policy}"):
                start, angles = angle_trace(
                    sim, args.task, policy, ep, args.max_steps, params, args.joint_step
                )
                rows.append(angles)
                if policy == POLICIES[0]:
                    starts.append(start)
            curves[policy] = np.stack(rows)
    finally:
        sim.close()
    horizons = sorted(
        {h for h in (10, 20, 25, 40, 50, 75, 100, 125, 150, 175, 200, 250, 300) if h <= args.max_steps}
        | {args.max_steps}
    )
    reach = {p: next((h for h in range(1, args.max_steps + 1)
                      if (a[:, h - 1] <= SUCCESS_TOL_DEG).mean() >= 0.9), None) for p, a in curves.items()}
    report = {
        "task": args.task,
        "episodes": args.episodes,
        "max_steps": args.max_steps,
        "starts": {
            "seeds": f"{EVAL_SEED_BASE}..{EVAL_SEED_BASE + args.episodes - 1}",
            "mean_start_angle_deg": round(float(np.mean(starts)), 2),
            "within_tolerance_at_start": int(np.sum(np.array(starts) <= SUCCESS_TOL_DEG)),
        },
        "lookahead_params": vars(params),
        "joint_step_rad": args.joint_step,
        "first_horizon_with_success_ge_0.9": reach,
        "by_horizon": {p: summarise(a, horizons) for p, a in curves.items()},
        "wall_s": round(time.time() - t0, 1),
        "command": f"python scripts/measure_skill_solvability.py --task {args.task} --episodes "
                   f"{args.episodes} "
        f"--max-steps {args.max_steps} --candidates {args.candidates} --lookahead {args.lookahead}"
        + (f" --joint-step {args.joint_step}" if args.joint_step is not None else ""),
    }
    out = args.output_dir / (args.task if args.joint_step is None else f"{args.task}_step{args.joint_step:g}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(report, indent=2) + "\n")
    np.savez_compressed(out / "traces.npz", **curves, starts=np.array(starts))
    plot(curves, out / "success_vs_horizon.png", args.task)
    lines = [f"# {args.task}: success vs episode length", "", f"{args.episodes} evaluation starts "
             f"(mean start angle {report['starts']['mean_start_angle_deg']} deg), `{report['command']}`", "",
             "| horizon | " + " | ".join(POLICIES) + " |", "|---|" + "---|" * len(POLICIES)]
    for h in horizons:
        cells = [f"{report['by_horizon'][p][str(h)]['success_rate']:.2f} "
                 f"({report['by_horizon'][p][str(h)]['mean_final_angle_deg']} deg)" for p in POLICIES]
        lines.append(f"| {h} | " + " | ".join(cells) + " |")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    (out / ENVIRONMENT_FILE).write_text(json.dumps(env, indent=2) + "\n")
    print(
        json.dumps(
            {k: report[k] for k in ("task", "episodes", "first_horizon_with_success_ge_0.9", "wall_s")}
        )
    )


if __name__ == "__main__":
    main()
