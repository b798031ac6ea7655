#!/usr/bin/env python
"""Snapshot a running skill experiment into docs/results/: its eval CSVs, the curves with the baselines, a
table.

    python scripts/skill_progress.py --runs=outputs/reproduce/skill_three_prong_pose_a \
        --output_dir=docs/results/skill_three_prong_pose_a

Why: a 100k-step run takes hours here, and the machine it runs on may be lost before the report at the end is
written; what the evaluations already showed must survive in git. Reads `<runs>/baselines.json` and every
`<runs>/runs/<arm>/seed<N>/eval.csv` (read only: the runs go on), copies the CSVs to `<output_dir>/eval_csv/`,
draws `progress.png` (success rate and mean final angle against environment steps and wall-clock, hold and
random baselines dotted) and writes `progress.md` (each run's last evaluation, best so far, steps/s, and how
often its training episodes reached the goal, by blocks of episodes, from its replay dataset).
`scripts/reproduce_skill.py` writes the final report once every seed has finished.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from reboot_lerobot.learner.metrics import plot_curves
from reboot_lerobot.loop.harness import eval_rows


def runs_of(root: Path) -> dict[str, dict[int, Path]]:
    """arm -> seed -> eval.csv, for every run that has evaluated at least once."""
    found: dict[str, dict[int, Path]] = {}
    for path in sorted(root.glob("runs/*/seed*/eval.csv")):
        arm, seed = path.parent.parent.name, int(path.parent.name.removeprefix("seed"))
        found.setdefault(arm, {})[seed] = path
    return found


def table(runs: dict[str, dict[int, list[dict[str, float]]]], threshold: float) -> list[str]:
    lines = ["| arm | seed | env steps | success (last) | mean final angle (deg) | best success (at steps) | "
             f"first >= {threshold:g} at | env steps/s |",
             "|---|---|---|---|---|---|---|---|"]
    for arm, seeds in runs.items():
        for seed, rows in sorted(seeds.items()):
            last = rows[-1]
            best = max(rows, key=lambda r: r["success_rate"])
            crossed = next((r["env_steps"] for r in rows if r["success_rate"] >= threshold), None)
            rate = last["env_steps"] / last["wall_s"] if last["wall_s"] > 0 else float("nan")
            lines.append(
                f"| {arm} | {seed} | {last['env_steps']:.0f} | {last['success_rate']:.2f} | "
                f"{last['final_angle_deg']:.1f} | {best['success_rate']:.2f} ({best['env_steps']:.0f}) | "
                f"{'not yet' if crossed is None else f'{crossed:.0f}'} | {rate:.2f} |"
            )
    return lines


def goal_contact(replay: Path, block: int = 40) -> list[tuple[int, float, float]]:
    """(first episode, share of the block's training episodes that were ever within the success tolerance,
    share of their steps that were) per block of `block` episodes of a replay dataset."""
    import numpy as np

    from reboot_lerobot.data import schemas as S
    from reboot_lerobot.data.reader import read_columns

    t = read_columns(replay, ["index", S.SUCCESS, "episode_index", S.IS_FINAL_OBS])
    keep = ~t[S.IS_FINAL_OBS].to_numpy(zero_copy_only=False)
    success = t[S.SUCCESS].to_numpy(zero_copy_only=False)[keep]
    episodes = t["episode_index"].to_numpy()[keep]
    ids = np.unique(episodes)
    touched = np.array([success[episodes == e].any() for e in ids])
    share = np.array([success[episodes == e].mean() for e in ids])
    return [(int(lo), float(touched[lo:lo + block].mean()), float(share[lo:lo + block].mean()))
            for lo in range(0, len(ids), block)]


def contact_lines(found: dict[str, dict[int, Path]]) -> list[str]:
    lines = ["Training episodes near the goal (blocks of 40 episodes: share that was ever within 5 degrees / "
             "share of all their steps within 5 degrees):", ""]
    for arm, seeds in found.items():
        for seed, path in sorted(seeds.items()):
            replay = path.parent / "replay"
            try:
                blocks = goal_contact(replay)
            except Exception as err:  # a live run may be writing a file this instant: say so, do not fail
                lines.append(f"- {arm} seed {seed}: replay not readable now ({type(err).__name__})")
                continue
            cells = ", ".join(f"{lo}+: {t:.2f} / {s:.3f}" for lo, t, s in blocks)
            lines.append(f"- {arm} seed {seed}: {cells}")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", required=True, help="the experiment's --output_dir")
    parser.add_argument("--output_dir", required=True, help="where the snapshot goes (under docs/results/)")
    parser.add_argument("--threshold", type=float, default=0.8, help="success rate the issue asks for")
    args = parser.parse_args()
    root, out = Path(args.runs), Path(args.output_dir)
    found = runs_of(root)
    if not found:
        raise SystemExit(f"--runs={root}: no <arm>/seed<N>/eval.csv under {root / 'runs'} yet")
    (out / "eval_csv").mkdir(parents=True, exist_ok=True)
    rows: dict[str, dict[int, list[dict[str, float]]]] = {}
    for arm, seeds in found.items():
        for seed, path in seeds.items():
            shutil.copyfile(path, out / "eval_csv" / f"{arm}_seed{seed}.csv")
            rows.setdefault(arm, {})[seed] = eval_rows(path, seed)
    baselines_file = root / "baselines.json"
    baselines = json.loads(baselines_file.read_text()) if baselines_file.exists() else {}
    if baselines:
        shutil.copyfile(baselines_file, out / "baselines.json")
    flat = {arm: [r for s in sorted(seeds) for r in seeds[s]] for arm, seeds in rows.items()}
    title = (
        f"{baselines.get('task', root.name)}, {baselines.get('episode_steps', '?')}-step episodes (in "
        "progress)"
    )
    plot_curves(
        flat, out / "progress.png", "success_rate", args.threshold, title, baselines.get("success_rate")
    )
    plot_curves(flat, out / "progress_angle.png", "final_angle_deg", None, title)
    lines = [
        f"# {title}",
        "",
        *table(rows, args.threshold),
        "",
        f"Baselines on the same starts and horizon: {baselines.get('success_rate', 'not measured')}.",
        "",
        *contact_lines(found),
        "",
    ]
    (out / "progress.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
