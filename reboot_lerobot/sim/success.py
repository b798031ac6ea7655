"""Task success exactly as the REBOOT paper's appendix ("Evaluation Success Criteria").

World frame (the whole toolkit): x points from the robot **to the wall**, y to the robot's left, z up. So
"pointing at the wall" is +x and "pointing at the robot" is -x.

Object frames (identity quaternion = the object resting as it lies in the palm, palm up):
- ``three_prong``: three legs in the object's xy plane at 0, 120 and 240 degrees; leg 0 along object +x.
- ``t_pipe``: the stem (the "vertical pipe" of the T) along object +x, the cross bar along object y.
- ``football``: the long axis along object x.

The angle is the full 3-D angle between an object axis (rotated into the world) and the goal direction, so a
tilted object counts its tilt against it: a leg 4 degrees off in yaw and 4 degrees tilted up is about 5.7
degrees off. For symmetric objects the smallest angle over the symmetric axes is used (three legs for the
3-prong, both ends of the long axis for the football). The stem of the T-pipe is not symmetric.
"""

from __future__ import annotations

import math

import numpy as np

TASKS: tuple[str, ...] = ("three_prong_pose_a", "three_prong_pose_b", "t_pipe", "football")

WALL = np.array([1.0, 0.0, 0.0])  # +x: the direction "to the wall"
ROBOT = -WALL  # -x: the direction "to the robot"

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


def goal_angle_deg(task: str, object_quat: np.ndarray) -> float:
    """Smallest 3-D angle (degrees) over the object's symmetric axes between the task axis and its goal."""
    _check_task(task)
    axes, goal = _TASK_AXES[task]
    world_axes = axes @ quat_to_mat(object_quat).T
    cos = np.clip(world_axes @ goal, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos.max())))


def is_success(task: str, object_quat: np.ndarray, tol_deg: float = 5.0) -> bool:
    """The paper's criterion: the goal angle is at most ``tol_deg`` (5 degrees)."""
    return goal_angle_deg(task, object_quat) <= tol_deg
