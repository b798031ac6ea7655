"""`reboot-sim-rollout`: a short scripted rollout of every simulated task, written as frames and a summary.

For each task (the four in-hand tasks, the reset pick-up with its hand-over, retried on a fresh table start up
to five times as the training loop would, and reposition) it runs a scripted policy in the task's Gymnasium
env and writes `<task>.gif` (overhead | palm side by side), one `contact_sheet.png` (a row of frames per task)
and `summary.json` (steps, success, drops, wall-clock per task).

    reboot-sim-rollout --output_dir=outputs/sim_rollout --steps=60 --image_size=128
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import draccus
import gymnasium as gym
import imageio.v3 as iio
import numpy as np

import reboot_lerobot.sim  # noqa: F401  (registers the RebootHand ids)
from reboot_lerobot.checks import check_fields
from reboot_lerobot.cli.entry import run_cli
from reboot_lerobot.progress import progress_bar
from reboot_lerobot.sim.scripted import ScriptedPush
from reboot_lerobot.sim.simulator import CRADLE
from reboot_lerobot.teleop.scripted_expert import ScriptedPickupExpert

IN_HAND = {
    "three_prong_pose_a": "RebootHand/ThreeProngPoseA-v0",
    "three_prong_pose_b": "RebootHand/ThreeProngPoseB-v0",
    "t_pipe": "RebootHand/TPipe-v0",
    "football": "RebootHand/Football-v0",
}


@dataclass
class SimRolloutConfig:
    output_dir: str = "outputs/sim_rollout"
    steps: int = 60  # control steps per in-hand / reposition rollout (10 Hz)
    image_size: int = 128
    seed: int = 0
    sheet_frames: int = 6  # frames per task in the contact sheet
    gif_fps: int = 10

    def __post_init__(self) -> None:
        if self.steps < 1:
            raise ValueError(f"steps={self.steps} must be >= 1")
        if not 16 <= self.image_size <= 480:
            raise ValueError(f"image_size={self.image_size} must be within 16..480 pixels")
        check_fields(self, seed=">=0", sheet_frames=">=1", gif_fps=">=1")


def _pair(obs: dict) -> np.ndarray:
    return np.concatenate([obs["pixels"]["overhead"], obs["pixels"]["palm"]], axis=1)


def finger_gait(t: int) -> np.ndarray:
    """A hand-written rotation gait (curl the three long fingers onto the object, sweep ADB, lift, return)."""
    adb = (-0.44, -0.44, 0.0, 0.44, 0.44, -0.44)[(t // 2) % 6]
    down = (t // 2) % 6 in (1, 2, 3, 4)
    q = CRADLE.copy()
    for f in range(3):
        q[4 * f : 4 * f + 4] = [adb, *((1.2, 1.75, 0.9) if down else (0.3, 0.3, 0.2))]
    return q.astype(np.float32)


def _in_hand(env_id: str, cfg: SimRolloutConfig) -> tuple[list[np.ndarray], dict]:
    env = gym.make(env_id, image_size=cfg.image_size, max_episode_steps=cfg.steps)
    obs, info = env.reset(seed=cfg.seed)
    frames, drops, ever, best = [_pair(obs)], 0, False, info["goal_angle_deg"]
    for t in range(cfg.steps):
        obs, _, terminated, truncated, info = env.step(finger_gait(t))
        frames.append(_pair(obs))
        ever |= info["success"]
        best = min(best, info["goal_angle_deg"])
        if terminated:
            drops += 1
            obs, info = env.reset(seed=cfg.seed + 1000 + drops)
        if truncated:
            break
    env.close()
    return frames, {"steps": len(frames) - 1, "success": bool(info["success"]), "success_ever": bool(ever),
                    "drops": drops, "final_goal_angle_deg": round(float(info["goal_angle_deg"]), 2),
                    "best_goal_angle_deg": round(float(best), 2)}


PICKUP_STEPS = 60  # the expert's hover -> lift fits well inside 6 s


def _reset_attempt(cfg: SimRolloutConfig, seed: int) -> tuple[list[np.ndarray], bool, bool, int]:
    env = gym.make("RebootHand/Reset-v0", object="three_prong", image_size=cfg.image_size)
    obs, _ = env.reset(seed=seed)
    sim = env.unwrapped.sim
    expert, frames = ScriptedPickupExpert(seed=seed), [_pair(obs)]
    expert.reset(sim)
    info = {"success": False}
    for _ in range(PICKUP_STEPS):
        obs, _, terminated, _, info = env.step(expert.act(sim).astype(np.float32))
        frames.append(_pair(obs))
        if terminated:
            break
    picked, n_pick, in_palm = bool(info["success"]), len(frames) - 1, False
    if picked:
        in_palm = sim.go_to_ready(
            on_step=lambda: frames.append(
                np.concatenate([sim.render("overhead"), sim.render("palm")], axis=1)
            )
        )
    env.close()
    return frames, picked, bool(in_palm), n_pick


def _reset(cfg: SimRolloutConfig, max_attempts: int = 5) -> tuple[list[np.ndarray], dict]:
    """Pick-up + hand-over, retried on a fresh table start (as the training loop does) up to max_attempts."""
    attempts = []
    for k in range(max_attempts):
        frames, picked, in_palm, n_pick = _reset_attempt(cfg, cfg.seed + k)
        attempts.append({"picked_up": picked, "in_palm": in_palm})
        if in_palm:
            break
    return frames, {
        "steps": len(frames) - 1,
        "pickup_steps": n_pick,
        "success": in_palm,
        "attempts": attempts,
        "drops": sum(a["picked_up"] and not a["in_palm"] for a in attempts),
    }


def _reposition(cfg: SimRolloutConfig) -> tuple[list[np.ndarray], dict]:
    env = gym.make("RebootHand/Reposition-v0", image_size=cfg.image_size, max_episode_steps=cfg.steps)
    obs, info = env.reset(seed=cfg.seed)
    start = info["distance_to_centre"]
    expert, frames, ret = ScriptedPush(env.unwrapped.sim), [_pair(obs)], 0.0
    for t in range(cfg.steps):
        obs, r, _, truncated, info = env.step(expert.action(t).astype(np.float32))
        frames.append(_pair(obs))
        ret += r
        if truncated:
            break
    env.close()
    return frames, {"steps": len(frames) - 1, "success": bool(info["success"]), "drops": 0,
                    "start_distance_m": round(float(start), 4),
                    "final_distance_m": round(float(info["distance_to_centre"]), 4), "return": round(ret, 2)}


def _label(img: np.ndarray, ok: bool) -> np.ndarray:
    """A green (success) or red bar on the left edge of a row."""
    bar = np.zeros((img.shape[0], 6, 3), np.uint8)
    bar[..., 1 if ok else 0] = 200
    return np.concatenate([bar, img], axis=1)


def rollout(cfg: SimRolloutConfig) -> dict:
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(task, lambda eid=eid: _in_hand(eid, cfg)) for task, eid in IN_HAND.items()]
    jobs += [("reset", lambda: _reset(cfg)), ("reposition", lambda: _reposition(cfg))]
    summary: dict[str, dict] = {}
    rows = []
    for task, fn in progress_bar(jobs, desc="sim rollouts", unit="task"):
        t0 = time.perf_counter()
        frames, stats = fn()
        stats["wall_s"] = round(time.perf_counter() - t0, 2)
        iio.imwrite(out / f"{task}.gif", np.stack(frames), duration=1000 / cfg.gif_fps, loop=0)
        picks = np.linspace(0, len(frames) - 1, cfg.sheet_frames).round().astype(int)
        rows.append(_label(np.concatenate([frames[i] for i in picks], axis=1), stats["success"]))
        summary[task] = stats
    iio.imwrite(out / "contact_sheet.png", np.concatenate(rows, axis=0))
    summary["_config"] = {"steps": cfg.steps, "image_size": cfg.image_size, "seed": cfg.seed,
                          "frames": "overhead | palm", "contact_sheet_rows": list(summary)}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    total = sum(v["wall_s"] for k, v in summary.items() if not k.startswith("_"))
    print(
        f"reboot-sim-rollout: {len(jobs)} tasks in {total:.1f} s -> {out}/ (GIFs, contact_sheet.png, "
        "summary.json)"
    )
    return summary


def main() -> None:
    from reboot_lerobot.data.writer_lock import acquire

    def body() -> dict:
        cfg = draccus.parse(SimRolloutConfig)
        with acquire(cfg.output_dir, flag="--output_dir"):  # one writer per output folder
            return rollout(cfg)

    run_cli(body)


if __name__ == "__main__":
    main()

__all__ = ["SimRolloutConfig", "finger_gait", "main", "rollout"]
