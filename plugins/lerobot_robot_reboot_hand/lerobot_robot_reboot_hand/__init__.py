"""LeRobot plugin entry: importing it registers the `reboot_hand` and `reboot_hand_sim` robot types."""

from reboot_lerobot.hand import (  # noqa: F401  (import registers the configs with draccus)
    RebootHand,
    RebootHandConfig,
    RebootHandSim,
    RebootHandSimConfig,
)
