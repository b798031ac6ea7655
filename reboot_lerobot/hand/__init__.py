"""The hand, the lowest layer: its constants and features, and the real hand as the LeRobot robot
`reboot_hand` (Dynamixel bus, OpenCV cameras, an arm). It imports nothing else of the toolkit; the sim twin
`reboot_hand_sim` lives in `reboot_lerobot.sim`.

Importing a robot name from here registers `reboot_hand` with LeRobot's `RobotConfig` registry; the plugin
distribution `lerobot_robot_reboot_hand` does so (and imports the sim twin), which is how stock
`lerobot-record` / `lerobot-teleoperate` find them. The names load lazily, so `reboot_lerobot.hand.features`
and `reboot_lerobot.hand.constants` (used by the simulator and the data layer) do not pull in LeRobot's robot
stack.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Arm": "arm", "ArmConfig": "arm", "FixedArm": "arm", "FixedArmConfig": "arm", "SawyerArm": "arm",
    "SawyerArmConfig": "arm", "make_arm": "arm",
    "RebootHandConfig": "config_reboot_hand",
    "RebootHand": "reboot_hand", "HandBusLostError": "reboot_hand",
    "UnsafeActionError": "safety",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
