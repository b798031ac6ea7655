"""The simulator's ground-truth in-hand reward as a batched function of stored rows.

State-based CPU experiments learn from the sim's ground-truth reward instead of VICE. "Relabelling" a prior row
for a new task then means recomputing that task's reward from the row's stored object state, the analogue of
the live classifier relabelling same-object rows, while other-object rows keep their frozen rewards.
"""

from __future__ import annotations

import numpy as np

from reboot_lerobot.sim.envs import DROP_PENALTY, SUCCESS_BONUS
from reboot_lerobot.sim.success import _TASK_AXES, _check_task

QUAT = slice(3, 7)  # quaternion wxyz inside observation.environment_state


def batched_goal_angle_rad(task: str, quats_wxyz: np.ndarray) -> np.ndarray:
    """`success.goal_angle_deg` for many quaternions at once, in radians."""
    _check_task(task)
    axes, goal = _TASK_AXES[task]
    q = np.asarray(quats_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    # Rotated goal direction in the object frame is cheaper: cos = axis . (R^T goal).
    rot = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], 1)  # (N, 3, 3)
    goal_in_obj = np.einsum("nji,j->ni", rot, goal)  # R^T goal
    cos = np.clip(goal_in_obj @ axes.T, -1.0, 1.0).max(axis=1)
    return np.arccos(cos)


def ground_truth_reward(task: str, env_state: np.ndarray, terminated: np.ndarray, tol_deg: float = 5.0) -> np.ndarray:
    """The in-hand envs' reward (see `reboot_lerobot.sim.envs.InHandEnv.step`) for next-observation rows."""
    angle = batched_goal_angle_rad(task, np.asarray(env_state)[:, QUAT])
    dropped = np.asarray(terminated, dtype=bool).reshape(-1)
    success = (angle <= np.radians(tol_deg)) & ~dropped
    return (-angle + SUCCESS_BONUS * success - DROP_PENALTY * dropped).astype(np.float32)
