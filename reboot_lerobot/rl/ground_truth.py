"""The simulator's ground-truth in-hand reward as a batched function of stored rows.

State-based CPU experiments learn from the sim's ground-truth reward instead of VICE. "Relabelling" a prior row
for a new task then means recomputing that task's reward from the row's stored object state, the analogue of
the live classifier relabelling same-object rows, while other-object rows keep their frozen rewards.
"""

from __future__ import annotations

import numpy as np

from reboot_lerobot.sim.envs import DROP_PENALTY, SUCCESS_BONUS
from reboot_lerobot.sim.success import goal_angles_deg

QUAT = slice(3, 7)  # quaternion wxyz inside observation.environment_state


def batched_goal_angle_rad(task: str, quats_wxyz: np.ndarray) -> np.ndarray:
    """`success.goal_angle_deg` for many quaternions at once, in radians."""
    return np.radians(goal_angles_deg(task, quats_wxyz))


def ground_truth_reward(task: str, env_state: np.ndarray, terminated: np.ndarray, tol_deg: float = 5.0) -> np.ndarray:
    """The in-hand envs' reward (see `reboot_lerobot.sim.envs.InHandEnv.step`) for next-observation rows."""
    angle = batched_goal_angle_rad(task, np.asarray(env_state)[:, QUAT])
    dropped = np.asarray(terminated, dtype=bool).reshape(-1)
    success = (angle <= np.radians(tol_deg)) & ~dropped
    return (-angle + SUCCESS_BONUS * success - DROP_PENALTY * dropped).astype(np.float32)
