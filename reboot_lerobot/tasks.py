"""The in-hand tasks, defined once: goal axes, symmetry, the 5-degree tolerance, the drop rule and the
ground-truth reward. The Gymnasium envs, the loop's ground-truth reward source, the goal-image collector and
the scripted controllers all read them from here.

Success is exactly as the REBOOT paper's appendix ("Evaluation Success Criteria").

World frame (the whole toolkit): x points from the robot **to the wall**, y to the robot's left, z up. So
"pointing at the wall" is +x and "pointing at the robot" is -x.

Object frames (identity quaternion = the object resting as it lies in the palm, palm up):
- ``three_prong``: three legs in the object's xy plane at 0, 120 and 240 degrees; leg 0 along object +x.
- ``t_pipe``: the stem (the "vertical pipe" of the T) along object +x, the cross bar along object y.
- ``football``: the long axis along object x.

The paper's criterion compares angles, |theta_leg - theta_goal| <= 5 degrees, i.e. headings in the table
plane: the angle is between the object axis's horizontal heading (the axis rotated into the world, projected
onto the xy plane) and the goal direction. Tilt does not count, since an object resting on curled fingers is
never exactly flat (the T-pipe and football sit 10-30 degrees tilted in the sim's cradle), but an axis tilted
more than MAX_TILT_DEG out of the table plane has no meaningful heading and never counts as pointing anywhere.
For symmetric objects the smallest angle over the symmetric axes is used (three legs for the 3-prong, both
ends of the long axis for the football). The stem of the T-pipe is not symmetric.
"""

from __future__ import annotations

import math

import numpy as np

TASKS: tuple[str, ...] = ("three_prong_pose_a", "three_prong_pose_b", "t_pipe", "football")

WALL = np.array([1.0, 0.0, 0.0])  # +x: the direction "to the wall"
ROBOT = -WALL  # -x: the direction "to the robot"
MAX_TILT_DEG = 60.0  # an axis tilted more than this out of the table plane has no heading
SUCCESS_TOL_DEG = 5.0  # the paper's criterion: |theta_axis - theta_goal| <= 5 degrees
DROP_DISTANCE = 0.10  # object centre farther than this from the palm centre = dropped (m)
# Evaluation episode i starts from seed EVAL_SEED_BASE + i (the training start distribution, fixed starts),
# kept apart from the training seeds so that no evaluation start is ever a training start.
EVAL_SEED_BASE = 10_000
# The ground-truth dense reward (state-based experiments; image-based runs learn from VICE instead):
#     r = -goal_angle_rad + SUCCESS_BONUS * success - DROP_PENALTY * dropped
SUCCESS_BONUS = 1.0
DROP_PENALTY = 10.0

_LEG_ANGLES = (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)
_LEGS = np.array([[math.cos(a), math.sin(a), 0.0] for a in _LEG_ANGLES])
_X = np.array([[1.0, 0.0, 0.0]])
_PM_X = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])

# task -> (object axes in the object frame, one per symmetric copy; goal direction in the world)
_TASK_AXES: dict[str, tuple[np.ndarray, np.ndarray]] = {
    "three_prong_pose_a": (_LEGS, WALL),  # any leg pointing straight at the wall
    "three_prong_pose_b": (_LEGS, ROBOT),  # any leg pointing straight at the robot (60 deg from Pose A)
    "t_pipe": (_X, ROBOT),  # the stem pointing straight at the robot
    "football": (_PM_X, WALL),  # the long axis along the wall-robot axis, either end
}

# Which object each task is for.
TASK_OBJECT: dict[str, str] = {
    "three_prong_pose_a": "three_prong",
    "three_prong_pose_b": "three_prong",
    "t_pipe": "t_pipe",
    "football": "football",
}


def quat_to_mat(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix of a MuJoCo (w, x, y, z) quaternion; it is normalised first."""
    q = np.asarray(quat_wxyz, dtype=np.float64).reshape(-1)
    if q.shape[0] != 4 or not np.all(np.isfinite(q)):
        raise ValueError(f"object_quat must be 4 finite numbers (w, x, y, z), got {quat_wxyz!r}")
    n = np.linalg.norm(q)
    if n < 1e-9:
        raise ValueError("object_quat has zero norm; pass a unit quaternion (w, x, y, z)")
    w, x, y, z = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _check_task(task: str) -> None:
    if task not in _TASK_AXES:
        raise ValueError(f"unknown task {task!r}; choose one of {TASKS}")


def quats_to_mats(quats_wxyz: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of (N, 4) MuJoCo (w, x, y, z) quaternions, normalised first."""
    q = np.asarray(quats_wxyz, dtype=np.float64).reshape(-1, 4)
    n = np.linalg.norm(q, axis=1, keepdims=True)
    if not np.all(np.isfinite(q)) or np.any(n < 1e-9):
        raise ValueError("object_quat must be finite, non-zero quaternions (w, x, y, z)")
    w, x, y, z = (q / n).T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], 1)


def goal_angles_deg(task: str, quats_wxyz: np.ndarray) -> np.ndarray:
    """`goal_angle_deg` for many orientations at once: (N, 4) -> (N,) degrees."""
    _check_task(task)
    axes, goal = _TASK_AXES[task]
    world = np.einsum("nij,aj->nai", quats_to_mats(quats_wxyz), axes)  # (N, axes, 3)
    horizontal = np.linalg.norm(world[..., :2], axis=-1)
    heading_cos = np.clip((world[..., :2] @ goal[:2]) / np.maximum(horizontal, 1e-12), -1.0, 1.0)
    angle = np.degrees(np.arccos(heading_cos))
    angle[horizontal < math.cos(math.radians(MAX_TILT_DEG))] = 180.0  # standing up: no heading
    return angle.min(axis=1)


def goal_angle_deg(task: str, object_quat: np.ndarray) -> float:
    """Smallest angle (degrees) over the object's symmetric axes between the axis's heading and the goal."""
    q = np.asarray(object_quat, dtype=np.float64).reshape(-1)
    if q.shape[0] != 4:
        raise ValueError(f"object_quat must be 4 numbers (w, x, y, z), got {object_quat!r}")
    quat_to_mat(q)  # validates with the single-quaternion error messages
    return float(goal_angles_deg(task, q[None])[0])


def is_success(task: str, object_quat: np.ndarray, tol_deg: float = SUCCESS_TOL_DEG) -> bool:
    """The paper's criterion: the goal angle is at most ``tol_deg`` (5 degrees)."""
    return goal_angle_deg(task, object_quat) <= tol_deg


def ground_truth_reward(angle_rad: np.ndarray | float, dropped: np.ndarray | bool) -> np.ndarray:
    """The in-hand ground-truth reward of the goal angle (radians) and the drop flag, elementwise.

    Success (within `SUCCESS_TOL_DEG` and not dropped) adds `SUCCESS_BONUS`, a drop costs `DROP_PENALTY`."""
    angle = np.asarray(angle_rad, dtype=np.float64)
    dropped = np.asarray(dropped, dtype=bool)
    success = (angle <= np.radians(SUCCESS_TOL_DEG)) & ~dropped
    return -angle + SUCCESS_BONUS * success - DROP_PENALTY * dropped
