"""The simulated REBOOT hand: MuJoCo model (built from `hand.constants`), simulator, Gymnasium environments
and the sim robot `reboot_hand_sim`. Layer 2: may import `hand` and `tasks` (docs/interfaces.md, "Layers").

Importing this package registers the `RebootHand/*` Gymnasium ids.
"""

import reboot_lerobot  # noqa: F401  (headless GL defaults before mujoco loads)
from reboot_lerobot.sim.envs import InHandEnv, RepositionEnv, ResetEnv, register_envs
from reboot_lerobot.sim.simulator import (
    JOINT_LOWER,
    JOINT_UPPER,
    OBJECTS,
    WRIST_LOWER,
    WRIST_READY,
    WRIST_UPPER,
    HandSimulator,
)
from reboot_lerobot.tasks import TASKS, goal_angle_deg, is_success

register_envs()

__all__ = [
    "HandSimulator",
    "InHandEnv",
    "ResetEnv",
    "RepositionEnv",
    "OBJECTS",
    "TASKS",
    "JOINT_LOWER",
    "JOINT_UPPER",
    "WRIST_LOWER",
    "WRIST_UPPER",
    "WRIST_READY",
    "goal_angle_deg",
    "is_success",
]
