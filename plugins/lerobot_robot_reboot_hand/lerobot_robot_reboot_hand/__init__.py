"""LeRobot plugin entry: importing it registers the `reboot_hand` and `reboot_hand_sim` robot types."""

from reboot_lerobot.hand import RebootHand, RebootHandConfig  # noqa: F401  (import registers the configs with draccus)
from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig  # noqa: F401
from reboot_lerobot.sim.reboot_hand_sim import RebootHandSim  # noqa: F401
