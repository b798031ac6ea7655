"""Reset teleoperation: the SpaceMouse (HID) and, in sim, a scripted pick-up expert. Layer 3: may import hand,
tasks and sim (docs/interfaces.md, "Layers")."""

from reboot_lerobot.teleop.config_spacemouse import SpaceMouseConfig
from reboot_lerobot.teleop.spacemouse import SpaceMouse

__all__ = ["SpaceMouse", "SpaceMouseConfig"]
