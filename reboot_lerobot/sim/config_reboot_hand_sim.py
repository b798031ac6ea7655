"""Config of the MuJoCo twin of the hand (`reboot_hand_sim`), registered with LeRobot.

`make_robot_from_config` strips "Config" from the class name and finds `RebootHandSim` in `reboot_hand_sim.py`
next to this module (the `config_` prefix dropped).
"""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.robots import RobotConfig

from reboot_lerobot.hand.config_reboot_hand import check_image_size

START_PLACEMENTS = ("palm", "table")


@RobotConfig.register_subclass("reboot_hand_sim")
@dataclass
class RebootHandSimConfig(RobotConfig):
    # Object in the scene: three_prong, t_pipe or football (reboot_lerobot.sim.simulator.OBJECTS).
    object: str = "three_prong"
    image_size: int = 128
    seed: int | None = 0
    # Where each connect/reset puts the object: "palm" (in-hand start) or "table" (pick-up start).
    start: str = "palm"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_image_size(self.image_size)
        if self.start not in START_PLACEMENTS:
            raise ValueError(f"start must be one of {START_PLACEMENTS}, got '{self.start}'")
