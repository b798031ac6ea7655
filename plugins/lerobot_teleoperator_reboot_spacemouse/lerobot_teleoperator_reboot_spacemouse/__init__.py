"""LeRobot plugin entry: importing it registers the `reboot_spacemouse` teleoperator type."""

from reboot_lerobot.teleop import SpaceMouse, SpaceMouseConfig  # noqa: F401
