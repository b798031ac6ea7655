"""Finger poses and wrist defaults the reset teleoperators command.

The discrete finger command of the paper switches between two whole-hand poses: open (fingers straight,
thumb opposed and clear of the palm) and a power grasp (all flexion joints curled). Joint order:
FINGER_JOINTS.
"""

from __future__ import annotations

import numpy as np

from reboot_lerobot.hand.features import FINGER_JOINTS

_OPEN = {j: 0.0 for j in FINGER_JOINTS}
_OPEN.update({"th_adb": 0.6, "th_mcp": 0.2})
_GRASP = {j: 0.0 for j in FINGER_JOINTS}
_GRASP.update(
    {f"{f}_{j}": v for f in ("ff", "mf", "rf") for j, v in (("mcp", 1.2), ("pip", 1.3), ("dip", 1.0))}
)
_GRASP.update({"th_mcp": 0.9, "th_adb": 0.9, "th_pip": 1.0, "th_dip": 0.8})

OPEN_POSE = np.array([_OPEN[j] for j in FINGER_JOINTS], dtype=np.float64)
POWER_GRASP_POSE = np.array([_GRASP[j] for j in FINGER_JOINTS], dtype=np.float64)


def _sim_constant(name: str) -> np.ndarray | None:
    try:
        from reboot_lerobot.sim import simulator
    except ImportError:
        return None
    value = getattr(simulator, name, None)
    return None if value is None else np.asarray(value, dtype=np.float64)


def clip_to_joint_limits(q: np.ndarray) -> np.ndarray:
    lo, hi = _sim_constant("JOINT_LOWER"), _sim_constant("JOINT_UPPER")
    return q if lo is None or hi is None else np.clip(q, lo, hi)


def open_pose() -> np.ndarray:
    return clip_to_joint_limits(OPEN_POSE.copy())


def grasp_pose() -> np.ndarray:
    return clip_to_joint_limits(POWER_GRASP_POSE.copy())


def wrist_bounds() -> tuple[np.ndarray, np.ndarray] | None:
    lo, hi = _sim_constant("WRIST_LOWER"), _sim_constant("WRIST_UPPER")
    return None if lo is None or hi is None else (lo, hi)


def wrist_start() -> np.ndarray:
    """Where a reset starts: the sim's table-start wrist when it defines one, else its ready pose."""
    for name in ("WRIST_TABLE_START", "WRIST_RAISED", "WRIST_READY"):
        v = _sim_constant(name)
        if v is not None:
            return v
    return np.array([0.0, 0.0, 0.25])
