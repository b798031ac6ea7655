"""The hand's physical constants: control rate, joint ranges, the wrist's workspace and ready pose.

They belong to the robot, not to its simulation: the real hand clamps to them, the simulator builds its MJCF
joints and actuators from them, and the policies scale their actions to them.
"""

from __future__ import annotations

import numpy as np

from .features import FINGER_JOINTS

CONTROL_HZ = 10  # one action per 100 ms, on the real hand and in sim

# Joint ranges (rad), per joint kind (fingers) or per thumb joint, close to the D'Hand's servo limits.
JOINT_RANGES: dict[str, tuple[float, float]] = {
    "adb": (-0.44, 0.44),
    "mcp": (-0.35, 1.57),
    "pip": (-0.17, 1.75),
    "dip": (-0.17, 1.57),
    "th_mcp": (-0.35, 1.57),
    "th_adb": (-0.60, 0.60),
    "th_pip": (-0.17, 1.75),
    "th_dip": (-0.17, 1.57),
}


def joint_range(joint: str) -> tuple[float, float]:
    """(lower, upper) of one of `FINGER_JOINTS` (rad)."""
    return JOINT_RANGES[joint] if joint.startswith("th_") else JOINT_RANGES[joint.split("_")[1]]


JOINT_LOWER = np.array([joint_range(j)[0] for j in FINGER_JOINTS])
JOINT_UPPER = np.array([joint_range(j)[1] for j in FINGER_JOINTS])

# Wrist workspace (m, world frame) of the arm's end-effector: the palm centre.
WRIST_LOWER = np.array([-0.32, -0.32, 0.03])
WRIST_UPPER = np.array([0.32, 0.32, 0.40])
WRIST_READY = np.array([0.0, 0.0, 0.25])  # palm up, in-hand phase
