"""Goal-angle traces of simple policies from the evaluation starts, and success read off them at any horizon.

The trivial baselines every in-hand curve is read against (hold the cradle, uniformly random joint targets)
and the solvability controller (`lookahead.py`) are causal, so one rollout of `steps` gives the success of
every episode length up to it: success at horizon H = within the 5-degree tolerance after step H and not
dropped.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from reboot_lerobot.sim.lookahead import LookaheadController, LookaheadParams
from reboot_lerobot.sim.simulator import CRADLE, JOINT_LOWER, JOINT_UPPER, HandSimulator
from reboot_lerobot.tasks import EVAL_SEED_BASE, SUCCESS_TOL_DEG, TASK_OBJECT, goal_angle_deg

POLICIES = ("lookahead", "hold", "random")
BASELINES = ("hold", "random")


def angle_trace(
    sim: HandSimulator,
    task: str,
    policy: str,
    episode: int,
    steps: int,
    params: LookaheadParams | None = None,
    joint_step: float | None = None,
) -> tuple[float, np.ndarray]:
    """Start angle of evaluation episode `episode`, and the goal angle after each step (inf once dropped).
    `joint_step` (rad): relative control, as a policy with `--learner.joint_step_rad` acts: `hold` is the zero
    offset (the fingers stay where they are), `random` uniform offsets, the lookahead's candidates capped."""
    if joint_step is not None:
        params = dataclasses.replace(params or LookaheadParams(), max_step_rad=joint_step)
    if policy not in POLICIES:
        raise ValueError(f"policy={policy!r}: choose one of {POLICIES}")
    sim.reset_in_palm(np.random.default_rng(EVAL_SEED_BASE + episode))
    start = goal_angle_deg(task, sim.object_pose()[1])
    rng = np.random.default_rng(episode)
    ctrl = LookaheadController(sim, task, params, seed=episode) if policy == "lookahead" else None
    angles = np.full(steps, math.inf)
    for t in range(steps):
        if ctrl is not None:
            q = ctrl.act()
        elif joint_step is not None:
            step = 0.0 if policy == "hold" else rng.uniform(-joint_step, joint_step, JOINT_LOWER.shape)
            q = np.clip(sim.joint_positions() + step, JOINT_LOWER, JOINT_UPPER)
        elif policy == "hold":
            q = CRADLE
        else:
            q = rng.uniform(JOINT_LOWER, JOINT_UPPER)
        sim.set_joint_targets(q)
        sim.step()
        if sim.object_dropped():
            break
        angles[t] = goal_angle_deg(task, sim.object_pose()[1])
    return start, angles


def success_at(angles: np.ndarray, horizon: int) -> float:
    """Success rate at `horizon` over the (episodes, steps) traces."""
    if not 1 <= horizon <= angles.shape[1]:
        raise ValueError(
            f"horizon={horizon} is invalid: it must be in [1, {angles.shape[1]}] (the traced steps)"
        )
    return float(np.mean(angles[:, horizon - 1] <= SUCCESS_TOL_DEG))


def baseline_success(
    task: str, horizon: int, episodes: int, joint_step: float | None = None
) -> dict[str, float]:
    """Hold and random success on the evaluation starts at `horizon`: the levels a learning curve must clear
    (in the run's action space: `joint_step` as in `angle_trace`)."""
    if episodes < 1 or horizon < 1:
        raise ValueError(f"episodes={episodes}, horizon={horizon}: both must be >= 1")
    sim = HandSimulator(TASK_OBJECT[task], render=False, seed=0)
    try:
        return {p: success_at(np.stack([angle_trace(sim, task, p, ep, horizon, joint_step=joint_step)[1]
                                        for ep in range(episodes)]),
                              horizon) for p in BASELINES}
    finally:
        sim.close()
