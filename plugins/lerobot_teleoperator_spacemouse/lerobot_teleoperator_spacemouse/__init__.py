"""LeRobot plugin entry: importing it registers the `spacemouse` teleoperator type."""

from reboot_lerobot.teleop import SpaceMouse, SpaceMouseConfig  # noqa: F401
