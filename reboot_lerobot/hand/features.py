"""The hand's feature names, shared by the real robot, its sim twin, the datasets and the policies.

One definition keeps the real hand, the simulator and every dataset column in the same order, so a policy
trained on sim data reads real data without remapping.
"""

from __future__ import annotations

import numpy as np

# First, middle and ring finger: ADB/MCP/PIP/DIP; thumb: MCP/ADB/PIP/DIP (the D'Hand's kinematic order).
FINGER_JOINTS: tuple[str, ...] = tuple(
    [f"{f}_{j}" for f in ("ff", "mf", "rf") for j in ("adb", "mcp", "pip", "dip")]
    + ["th_mcp", "th_adb", "th_pip", "th_dip"]
)
WRIST_KEYS: tuple[str, ...] = ("wrist.x", "wrist.y", "wrist.z")
CAMERAS: tuple[str, ...] = ("overhead", "palm")

JOINT_KEYS: tuple[str, ...] = tuple(f"{j}.pos" for j in FINGER_JOINTS)
STATE_KEYS: tuple[str, ...] = JOINT_KEYS + WRIST_KEYS  # order of observation.state (19)
ACTION_KEYS: tuple[str, ...] = JOINT_KEYS + WRIST_KEYS  # order of the robot's 19-D action

NUM_JOINTS = len(FINGER_JOINTS)
STATE_DIM = len(STATE_KEYS)
IN_HAND_ACTION_DIM = NUM_JOINTS
RESET_ACTION_DIM = len(ACTION_KEYS)


def observation_features(height: int, width: int) -> dict[str, type | tuple[int, int, int]]:
    """LeRobot `Robot.observation_features`: floats are packed into observation.state in this order."""
    feats: dict[str, type | tuple[int, int, int]] = {k: float for k in STATE_KEYS}
    feats.update({cam: (height, width, 3) for cam in CAMERAS})
    return feats


def action_features() -> dict[str, type]:
    return {k: float for k in ACTION_KEYS}


def state_vector(obs: dict) -> np.ndarray:
    """The 19-D observation.state (16 joints then wrist xyz) from a robot observation dict."""
    return np.array([obs[k] for k in STATE_KEYS], dtype=np.float32)


def action_dict(vec: np.ndarray) -> dict[str, float]:
    """A robot action dict from a 19-D vector (16 joint targets then wrist xyz)."""
    vec = np.asarray(vec, dtype=np.float64).reshape(-1)
    if vec.shape[0] != RESET_ACTION_DIM:
        raise ValueError(f"action has {vec.shape[0]} values; a hand action has {RESET_ACTION_DIM} "
                         f"(16 joint targets then wrist x, y, z)")
    return {k: float(v) for k, v in zip(ACTION_KEYS, vec, strict=True)}


def action_vector(action: dict) -> np.ndarray:
    return np.array([action[k] for k in ACTION_KEYS], dtype=np.float64)
