#!/usr/bin/env python
"""How well a VICE classifier's reward tracks the simulator's ground truth, on held-out replay episodes.

    reboot-collect-goals --task=three_prong_pose_b --root=outputs/goals/three_prong_pose_b
    reboot-train-vice --goal.root=outputs/goals/three_prong_pose_b --negatives='[{root: <replay>}]' \
        --output_dir=outputs/vice/pose_b --steps=300
    python scripts/vice_vs_ground_truth.py --vice=outputs/vice/pose_b --replay=<replay> \
        --task=three_prong_pose_b

The replay must be a sim run's (it stores the object state next to the images). Frames come from the negative
episodes `reboot-train-vice` held out (its eval.json) when the classifier trained on this replay, and from
every episode of a replay it never saw (another run's, `--episodes=auto`) or without an eval.json. Reports the
Spearman rank correlation of the reward log p(goal | o) with minus the goal angle, the ROC-AUC of the reward
for the paper's 5-degree success, and the mean reward per goal-angle bin; writes results.json, results.md and
reward_vs_angle.png (each frame's reward against its goal angle) in --output_dir.

With `--goals=<goal dataset>` it also measures what else the reward could follow: the hand's finger posture.
Each replay frame's posture distance is the L2 distance (rad) of its 16 finger joints to the nearest goal
frame's; the report gives the reward's rank correlation with minus that distance, the mean reward per distance
quartile, and the rank correlation with the goal angle within each quartile (does the reward track the
object's orientation once the hand looks like the goal images' hand?). `--goal_sets <dataset> ...` scores
whole goal sets collected otherwise, e.g. with another `--random_scale` or another task's goal pose: a
classifier that reads the object gives the right pose high scores whatever the fingers, and the wrong pose low
ones.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

ANGLE_BINS = (0.0, 5.0, 15.0, 30.0, 60.0, 180.0)


def heldout_episodes(vice_dir: Path) -> list[int] | None:
    path = vice_dir / "eval.json"
    if not path.exists():
        return None
    return [int(e) for e in json.loads(path.read_text())["heldout_negative_episodes"]]


def trained_on(vice_dir: Path, replay: Path) -> bool | None:
    """Whether `replay` is one of the classifier's negative datasets (its eval.json config); None: not
    recorded."""
    path = vice_dir / "eval.json"
    if not path.exists():
        return None
    negatives = json.loads(path.read_text()).get("config", {}).get("negatives") or []
    roots = [Path(n["root"]).resolve() for n in negatives if n.get("root")]
    return replay.resolve() in roots


def select_episodes(vice_dir: Path, replay: Path, mode: str) -> tuple[list[int] | None, str]:
    """The replay episodes to score and how they were chosen. `auto`: the held-out ones when the classifier
    trained on this replay, every episode when it did not (another run's replay is held out whole); `heldout`,
    `all`."""
    if mode not in ("auto", "heldout", "all"):
        raise ValueError(f"--episodes={mode!r}: one of auto, heldout, all")
    held = heldout_episodes(vice_dir)
    if mode == "all" or (mode == "auto" and held is None):
        return None, "all"
    if mode == "auto" and trained_on(vice_dir, replay) is False:
        return None, "all (a replay the classifier never trained on)"
    if held is None:
        raise FileNotFoundError(
            f"--episodes=heldout but {vice_dir}/eval.json is missing: no held-out episodes"
        )
    return held, "held out by reboot-train-vice"


def goal_angles_of(task: str, env_state: np.ndarray) -> np.ndarray:
    """Each frame's goal angle (deg) from the sim's object state (position, quaternion, velocities)."""
    from reboot_lerobot.tasks import goal_angles_deg

    return goal_angles_deg(task, env_state[:, 3:7].astype(np.float64))


def posture_distance(joints: np.ndarray, goal_joints: np.ndarray, chunk: int = 512) -> np.ndarray:
    """L2 distance (rad) of each row of `joints` to its nearest row of `goal_joints` (both (n, 16))."""
    out = np.empty(len(joints))
    for i in range(0, len(joints), chunk):
        d = np.linalg.norm(joints[i:i + chunk, None, :] - goal_joints[None, :, :], axis=-1)
        out[i:i + chunk] = d.min(axis=1)
    return out


def _rounded(x: float, digits: int) -> float | None:
    """JSON has no NaN: a statistic that is undefined (constant input, too few frames) is None."""
    return None if not np.isfinite(x) else round(float(x), digits)


def posture_analysis(logp: np.ndarray, angle: np.ndarray, dist: np.ndarray) -> dict:
    """The reward against finger posture, and against the goal angle within each posture quartile."""
    from scipy.stats import spearmanr

    rho = spearmanr(logp, -dist)
    edges = np.quantile(dist, [0.0, 0.25, 0.5, 0.75, 1.0])
    quartiles = []
    for q, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        m = (dist >= lo) & ((dist <= hi) if q == 3 else (dist < hi))
        r = spearmanr(logp[m], -angle[m]).statistic if m.sum() > 2 else float("nan")
        quartiles.append(
            {
                "posture_distance_rad": [round(float(lo), 3), round(float(hi), 3)],
                "frames": int(m.sum()),
                "mean_log_p": _rounded(logp[m].mean(), 3) if m.any() else None,
                "spearman_log_p_vs_minus_angle": _rounded(r, 4),
            }
        )
    return {"spearman_log_p_vs_minus_posture_distance": _rounded(rho.statistic, 4),
            "spearman_p_value": float(rho.pvalue) if np.isfinite(rho.pvalue) else None,
            "by_posture_quartile": quartiles}


def score_goal_set(reward, root: Path, task: str) -> dict:
    """A whole goal-image set through the classifier: does it score a set collected another way (another
    finger noise, another goal pose) as the goal?"""
    from lerobot.datasets.io_utils import load_info

    from reboot_lerobot.data import schemas as S
    from reboot_lerobot.data.meta import read_reboot_meta
    from reboot_lerobot.data.reader import read_frames
    from reboot_lerobot.rewards.frames import index_table

    info = load_info(root).to_dict()
    table = index_table(root)
    keys = [*reward.image_keys, *([S.ENV_STATE] if S.ENV_STATE in info["features"] else [])]
    frames = read_frames(root, info, table, np.arange(len(table)), keys)
    logp = np.asarray(reward({k: frames[k] for k in reward.image_keys}), dtype=np.float64)
    meta = read_reboot_meta(root)
    out = {"set": str(root), "task": meta.get("task"), "random_scale": meta.get("random_scale"),
           "frames": int(len(logp)), "mean_log_p": round(float(logp.mean()), 3),
           "log_p_q10_50_90": np.quantile(logp, [0.1, 0.5, 0.9]).round(3).tolist()}
    if S.ENV_STATE in frames:
        angle = goal_angles_of(task, frames[S.ENV_STATE])
        out["goal_angle_median_deg"] = round(float(np.median(angle)), 1)
        out["goal_angle_max_deg"] = round(float(angle.max()), 1)
        out["within_5deg_fraction"] = round(float((angle <= 5.0).mean()), 4)
    return out


def goal_joints(goals: Path) -> np.ndarray:
    from reboot_lerobot.data import schemas as S
    from reboot_lerobot.data.reader import read_columns
    from reboot_lerobot.hand.features import NUM_JOINTS

    table = read_columns(goals, ["index", S.STATE])
    if S.STATE not in table.column_names:
        raise KeyError(
            f"--goals={goals} has no {S.STATE}: the posture analysis needs the goal frames' joint positions"
        )
    return np.stack(table.column(S.STATE).to_numpy(zero_copy_only=False))[:, :NUM_JOINTS]


def evaluate(vice_dir: Path, replay: Path, task: str, max_frames: int = 4000, seed: int = 0,
             goals: Path | None = None, plot: Path | None = None, goal_sets: tuple[Path, ...] = (),
             episode_mode: str = "auto") -> dict:
    from lerobot.datasets.io_utils import load_info
    from scipy.stats import spearmanr

    from reboot_lerobot.data import schemas as S
    from reboot_lerobot.data.reader import read_frames
    from reboot_lerobot.rewards import load_vice
    from reboot_lerobot.rewards.frames import index_table
    from reboot_lerobot.rewards.metrics import roc_auc

    reward = load_vice(
        vice_dir / "pretrained_model" if (vice_dir / "pretrained_model").is_dir() else vice_dir
    )
    info = load_info(replay).to_dict()
    if S.ENV_STATE not in info["features"]:
        raise KeyError(f"{replay} has no {S.ENV_STATE}: the ground truth needs a sim run's replay")
    if goals is not None and S.STATE not in info["features"]:
        raise KeyError(
            f"{replay} has no {S.STATE}: the posture analysis (--goals) needs the replay's joint positions"
        )
    table = index_table(replay)
    episodes = table.column("episode_index").to_numpy()
    held, chosen = select_episodes(vice_dir, replay, episode_mode)
    rows = np.flatnonzero(np.isin(episodes, held)) if held is not None else np.arange(len(table))
    if len(rows) > max_frames:
        rows = np.sort(np.random.default_rng(seed).choice(rows, size=max_frames, replace=False))
    keys = [*reward.image_keys, S.ENV_STATE, *([S.STATE] if goals is not None else [])]
    frames = read_frames(replay, info, table, rows, keys)
    logp = np.asarray(reward({k: frames[k] for k in reward.image_keys}), dtype=np.float64)
    angle = goal_angles_of(task, frames[S.ENV_STATE])
    success = angle <= 5.0
    rho = spearmanr(logp, -angle)
    bins = []
    for lo, hi in zip(ANGLE_BINS[:-1], ANGLE_BINS[1:]):
        m = (angle >= lo) & (angle < hi)
        bins.append({"angle_deg": [lo, hi], "frames": int(m.sum()),
                     "mean_log_p": None if not m.any() else round(float(logp[m].mean()), 3)})
    if plot is not None:
        from reboot_lerobot.rewards.plots import plot_reward_vs_angle

        plot_reward_vs_angle(logp, angle, plot, f"VICE reward vs goal angle: {task} ({vice_dir.name})")
    posture = None
    if goals is not None:
        from reboot_lerobot.hand.features import NUM_JOINTS

        joints, goal = (
            frames[S.STATE][:, :NUM_JOINTS].astype(np.float64),
            goal_joints(goals).astype(np.float64),
        )
        dist = posture_distance(joints, goal)
        # how widely each set's fingers vary (std per joint, averaged over the 16), and how close goal frames
        # are to each other: a replay-to-goal gap far above the goal-to-goal one means posture alone can tell
        # them apart
        posture = {
            "goals": str(goals),
            "replay_joint_std_rad": round(float(joints.std(axis=0).mean()), 3),
            "goal_joint_std_rad": round(float(goal.std(axis=0).mean()), 3),
            "goal_to_other_goal_distance_max_rad": round(
                float(posture_distance(goal[::2], goal[1::2]).max()), 3
            )
            if len(goal) > 1
            else None,
            **posture_analysis(logp, angle, dist),
        }
    return {
        "vice": str(vice_dir), "replay": str(replay), "task": task, "frames": int(len(rows)),
        "episodes": chosen, "episode_indices": sorted({int(e) for e in episodes[rows]}),
        "spearman_log_p_vs_minus_angle": round(float(rho.statistic), 4),
        "spearman_p_value": float(rho.pvalue),
        "success_frames": int(success.sum()),
        "roc_auc_success_5deg": round(float(roc_auc(success, logp)), 4) if 0 < success.sum() < len(success)
        else None,
        "by_angle": bins,
        **({"posture": posture} if posture is not None else {}),
        **({"goal_sets": [score_goal_set(reward, g, task) for g in goal_sets]} if goal_sets else {}),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vice", required=True, type=Path, help="reboot-train-vice output_dir (or a checkpoint)")
    ap.add_argument("--replay", required=True, type=Path, help="a sim run's replay dataset root")
    ap.add_argument("--task", required=True)
    ap.add_argument("--max_frames", type=int, default=4000)
    ap.add_argument("--goals", type=Path, default=None,
                    help="the classifier's goal dataset: also measure the reward against finger posture")
    ap.add_argument("--goal_sets", type=Path, nargs="*", default=(),
                    help="goal datasets collected otherwise (another noise, another pose) to score whole")
    ap.add_argument(
        "--episodes",
        choices=("auto", "heldout", "all"),
        default="auto",
        help="auto: the held-out episodes of a replay the classifier trained on, else every episode",
    )
    ap.add_argument("--output_dir", type=Path, default=Path("outputs/vice_vs_ground_truth"))
    args = ap.parse_args(argv)
    args.output_dir.mkdir(parents=True, exist_ok=True)
    out = evaluate(args.vice, args.replay, args.task, args.max_frames, goals=args.goals,
                   plot=args.output_dir / "reward_vs_angle.png", goal_sets=tuple(args.goal_sets),
                   episode_mode=args.episodes)
    (args.output_dir / "results.json").write_text(json.dumps(out, indent=2))
    from reboot_lerobot.provenance import write_environment

    write_environment(args.output_dir)
    lines = [
        f"# VICE reward vs ground truth: {args.task}",
        "",
        f"{out['frames']} frames ({out['episodes']} episodes) of `{args.replay}`; classifier `{args.vice}`.",
        "",
        f"- Spearman rank correlation of log p(goal | o) with minus the goal angle: "
        f"{out['spearman_log_p_vs_minus_angle']:.3f}",
        f"- ROC-AUC of log p(goal | o) for success (goal angle <= 5 deg, {out['success_frames']} frames): "
        f"{out['roc_auc_success_5deg']}",
        "",
        "| goal angle (deg) | frames | mean log p |",
        "|---|---|---|",
    ]
    lines += [f"| {b['angle_deg'][0]:g}-{b['angle_deg'][1]:g} | {b['frames']} | {b['mean_log_p']} |"
              for b in out["by_angle"]]
    if "posture" in out:
        p = out["posture"]
        lines += [
            "",
            f"Finger posture (distance of the 16 finger joints to the nearest goal frame's, `{p['goals']}`; "
            f"std per joint: replay {p['replay_joint_std_rad']}, goals {p['goal_joint_std_rad']} rad):",
            f"- Spearman rank correlation of log p(goal | o) with minus the posture distance: "
            f"{p['spearman_log_p_vs_minus_posture_distance']:.3f}",
            "",
            "| posture distance (rad) | frames | mean log p | Spearman log p vs minus goal angle |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {q['posture_distance_rad'][0]:g}-{q['posture_distance_rad'][1]:g} | {q['frames']} | "
            f"{q['mean_log_p']} | {q['spearman_log_p_vs_minus_angle']} |"
            for q in p["by_posture_quartile"]
        ]
    if "goal_sets" in out:
        lines += [
            "",
            "Goal sets scored whole:",
            "",
            "| set | task | random_scale | frames | goal angle median / max (deg) | "
            "mean log p | log p q10 / q50 / q90 |",
            "|---|---|---|---|---|---|---|",
        ]
        lines += [f"| `{g['set']}` | {g['task']} | {g['random_scale']} | {g['frames']} | "
                  f"{g.get('goal_angle_median_deg')} / {g.get('goal_angle_max_deg')} | {g['mean_log_p']} | "
                  f"{' / '.join(f'{v:g}' for v in g['log_p_q10_50_90'])} |" for g in out["goal_sets"]]
    (args.output_dir / "results.md").write_text("\n".join(lines) + "\n")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
