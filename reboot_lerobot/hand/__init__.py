"""The hand as LeRobot robots: `reboot_hand` (Dynamixel bus, OpenCV cameras, an arm) and `reboot_hand_sim`.

Importing a robot name from here registers both robot types with LeRobot's `RobotConfig` registry; the plugin
distribution `lerobot_robot_reboot_hand` does so, which is how stock `lerobot-record` / `lerobot-teleoperate`
find them. The names load lazily, so `reboot_lerobot.hand.features` (used by the simulator and the data layer)
does not pull in LeRobot's robot stack.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Arm": "arm", "ArmConfig": "arm", "FixedArm": "arm", "FixedArmConfig": "arm", "SawyerArm": "arm",
    "SawyerArmConfig": "arm", "make_arm": "arm",
    "RebootHandConfig": "config_reboot_hand", "RebootHandSimConfig": "config_reboot_hand",
    "RebootHand": "reboot_hand", "HandBusLostError": "reboot_hand",
    "RebootHandSim": "reboot_lerobot.sim.reboot_hand_sim",
    "UnsafeActionError": "safety",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module = _EXPORTS[name]
    value = getattr(importlib.import_module(module if "." in module else f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
