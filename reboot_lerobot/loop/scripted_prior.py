"""A scripted in-hand prior: the rotation expert's episodes recorded through the real loop, for experiments
whose CPU cannot train the prior task first, and the summary of a replay dataset that reports print."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from reboot_lerobot.loop.config import RebootTrainConfig
from reboot_lerobot.loop.scales import SimScale, sim_train_config

if TYPE_CHECKING:
    from reboot_lerobot.sim.lookahead import LookaheadParams
    from reboot_lerobot.sim.scripted import RotationGait


def as_policy_action(cfg: RebootTrainConfig, frame: dict[str, np.ndarray], targets: np.ndarray) -> np.ndarray:
    """A controller's absolute joint targets in the run's action space: unchanged, or under relative control
    (`learner.joint_step_rad`) the offsets from the present joint positions (the loop clips them to the
    step)."""
    if cfg.learner.joint_step_rad is None:
        return targets
    from reboot_lerobot.data.schemas import STATE

    return targets - np.asarray(frame[STATE][:targets.shape[0]], dtype=np.float64)


def record_scripted_in_hand_prior(cfg: RebootTrainConfig, gait: RotationGait,
                                  noise: float = 0.1) -> dict[str, float]:
    """`cfg`'s task run by the scripted rotation expert instead of the policy, through the real loop (resets,
    replay dataset, frozen rewards at the end), with no learning: the in-hand prior of a trained task's replay
    when the CPU cannot train one. Gaussian action noise = `noise` x each joint's half-range."""
    from reboot_lerobot.data.schemas import ENV_STATE
    from reboot_lerobot.hand.constants import JOINT_LOWER, JOINT_UPPER
    from reboot_lerobot.sim.scripted import ScriptedRotate

    if not cfg.is_sim:
        raise ValueError("the scripted rotation expert reads the simulator's object pose: "
                         "robot.type=reboot_hand_sim")
    expert = ScriptedRotate(gait, cfg.task)
    half = (JOINT_UPPER - JOINT_LOWER) / 2

    # the draws the trainer's own generator gave (no prior, no learning)
    rng = np.random.default_rng(cfg.seed)
    steps = 0

    def act(frame: dict[str, np.ndarray], explore: bool, warm_up: bool) -> np.ndarray:
        nonlocal steps
        quat = np.asarray(frame[ENV_STATE], dtype=np.float64)[3:7]
        steps += 1
        a = expert.action(quat, steps) + rng.normal(0.0, noise, half.shape) * half
        return as_policy_action(cfg, frame, np.clip(a, JOINT_LOWER, JOINT_UPPER))

    return _record_without_learning(cfg, act)


def record_lookahead_in_hand_prior(
    cfg: RebootTrainConfig, params: LookaheadParams | None = None
) -> dict[str, float]:
    """`cfg`'s task run by the sampling lookahead controller (`sim/lookahead.py`) instead of the policy,
    through the real loop with no learning: a replay of the task done well (0.94 success on Pose A at 150
    steps). As a prior it is the learner's positive control: RLPD given it must learn the task fast; if it
    does not, the learner or its inputs are at fault, not exploration."""
    from reboot_lerobot.sim.lookahead import LookaheadController

    if not cfg.is_sim:
        raise ValueError(
            "the lookahead controller simulates the simulator's future: robot.type=reboot_hand_sim"
        )
    state: dict[str, object] = {"time": 0.0}  # the controller, once the trainer's simulator exists

    def act(frame: dict[str, np.ndarray], explore: bool, warm_up: bool) -> np.ndarray:
        ctrl = state["controller"]
        if ctrl.sim.data.time < state["time"]:  # a reset rewound the clock: a new episode
            ctrl.reset()
        state["time"] = ctrl.sim.data.time
        return as_policy_action(cfg, frame, ctrl.act())

    def built(trainer) -> None:
        state["controller"] = LookaheadController(trainer.robot.simulator, cfg.task, params, seed=cfg.seed)

    return _record_without_learning(cfg, act, built)


def _record_without_learning(cfg: RebootTrainConfig, act, on_built=None) -> dict[str, float]:
    """Run `cfg` through the real loop with `act` choosing every action, no update and no evaluation; mark the
    folder done with the replay's summary. `on_built(trainer)` runs once the trainer (and its robot) exist."""
    from reboot_lerobot.loop.autonomous import RebootTrainer

    # learning starts after start_steps: past the run's end, so never; nor any evaluation
    cfg = replace(cfg, start_steps=cfg.total_env_steps + 1, eval_every=cfg.total_env_steps + 1)
    t0 = time.perf_counter()
    trainer = RebootTrainer(cfg, act=act)
    if on_built is not None:
        on_built(trainer)
    trainer.run()
    stats = {**replay_stats(cfg.out / "replay"), "wall_s": time.perf_counter() - t0}
    (cfg.out / "done.json").write_text(json.dumps(stats))
    return stats


def lookahead_prior_replay(scale: SimScale, task: str, out: Path, steps: int, seed: int = 100) -> str:
    """Record (once) `steps` transitions of the lookahead controller on `task` into `out` (a run folder) and
    return its replay root. `seed` draws the resets: not one of the compared runs' seeds."""
    out = Path(out)
    if not (out / "done.json").exists():
        # a stopped recording resumes
        run = replace(sim_train_config(scale, task, out, seed, steps), resume=True)
        print(f"lookahead prior on {task}:", record_lookahead_in_hand_prior(run), flush=True)
    return str(out / "replay")


def scripted_prior_replay(scale: SimScale, task: str, out: Path, steps: int, noise: float, gait_file: Path,
                          seed: int = 0) -> str:
    """Record (once) `steps` transitions of the scripted rotation expert on `task` into `out` (a run folder)
    and return its replay root. The gait is searched once per object and kept in `gait_file` (a few minutes).
    `seed` draws the resets and the action noise: not one of the compared runs' seeds, or their starts repeat
    the prior's."""
    from reboot_lerobot.sim.scripted import RotationGait, search_rotation_gait
    from reboot_lerobot.tasks import TASK_OBJECT

    out = Path(out)
    if not (out / "done.json").exists():
        gait_file = Path(gait_file)
        if gait_file.exists():
            gait = RotationGait.from_json(json.loads(gait_file.read_text())["gait"])
        else:
            gait, search = search_rotation_gait(TASK_OBJECT[task])
            gait_file.parent.mkdir(parents=True, exist_ok=True)
            gait_file.write_text(json.dumps({"gait": gait.to_json(), "search": search}, indent=1))
            print("rotation gait:", search, flush=True)
        run = sim_train_config(scale, task, out, seed, steps)
        print(f"scripted prior on {task}:", record_scripted_in_hand_prior(run, gait, noise), flush=True)
    return str(out / "replay")


def replay_stats(root: Path) -> dict[str, float]:
    """Transitions, mean reward and the fraction of episodes that end in success, of a replay dataset."""
    import pyarrow.compute as pc

    from reboot_lerobot.data.reader import read_columns

    t = read_columns(Path(root), ["index", "next.reward", "next.success", "episode_index",
                                  "complementary_info.is_final_obs"])
    t = t.filter(pc.invert(t["complementary_info.is_final_obs"]))
    episodes = t["episode_index"].to_numpy()
    last = np.r_[episodes[1:] != episodes[:-1], True]
    return {"transitions": t.num_rows, "episodes": int(last.sum()),
            "reward_mean": float(np.mean(t["next.reward"].to_numpy())),
            "final_success_rate": float(np.mean(t["next.success"].to_numpy()[last]))}
