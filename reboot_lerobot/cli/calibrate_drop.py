"""`reboot-calibrate-drop`: record the palm camera's empty-palm reference that lets the real hand see a drop.

    reboot-calibrate-drop --robot.type=reboot_hand --robot.port=/dev/ttyUSB0 --output=outputs/drop/palm.npz
    reboot-train ... --drop_reference=outputs/drop/palm.npz

The operator is asked to empty the palm (hand in the in-hand pose), then to put the object on it; each time
the fingers move through small random targets while `frames` palm frames are recorded. The threshold sits
midway between the two; a camera that cannot separate them is refused. On `reboot_hand_sim` the object is
moved by the simulator instead of the operator (a check of the procedure, not needed for sim training).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np
from lerobot.robots import RobotConfig

import reboot_lerobot.hand  # noqa: F401  (registers reboot_hand / reboot_hand_sim)
from reboot_lerobot.checks import check_fields, check_robot_fields
from reboot_lerobot.cli.entry import run_cli
from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig


@dataclass
class CalibrateDropConfig:
    robot: RobotConfig = field(default_factory=lambda: RebootHandSimConfig(image_size=64, start="palm"))
    output: str = "outputs/drop/palm_reference.npz"
    frames: int = 40  # palm frames per condition (empty, holding)
    random_scale: float = 0.15  # finger motion around the present pose (rad)
    consecutive: int = 2  # frames in a row that must look empty before a drop is declared
    seed: int = 0

    def __post_init__(self) -> None:
        if self.frames < 3:
            raise ValueError(f"frames={self.frames}: record at least 3 frames per condition")
        check_fields(self, random_scale=">=0", consecutive=">=1", seed=">=0")
        check_robot_fields(self.robot)
        out = Path(self.output)
        if out.suffix != ".npz":
            raise ValueError(f"output={self.output!r} must end in .npz")
        if out.exists():
            raise FileExistsError(f"{out} exists; choose another --output (a reference is never overwritten)")


def calibrate(cfg: CalibrateDropConfig) -> dict:
    from lerobot.robots.utils import make_robot_from_config

    from reboot_lerobot.hand.drop_detection import record_drop_reference

    robot = make_robot_from_config(cfg.robot)
    robot.connect()
    try:
        sim = getattr(robot, "simulator", None)
        hooks = {}
        if sim is not None:
            far = sim.palm_centre() + np.array([0.3, 0.3, 0.0])
            far[2] = 0.05
            hooks = {"on_remove": lambda: sim.place_object(far, np.array([1.0, 0, 0, 0])),
                     "on_place": lambda: robot.reset("palm")}
        detector = record_drop_reference(
            robot,
            frames=cfg.frames,
            random_scale=cfg.random_scale,
            rng=np.random.default_rng(cfg.seed),
            consecutive=cfg.consecutive,
            **hooks,
        )
    finally:
        robot.disconnect()
    path = detector.save(cfg.output)
    return {"output": str(path), "threshold": round(detector.threshold, 4), "references": len(detector.empty),
            "consecutive": detector.consecutive}


def main() -> None:
    # draccus.parse, not draccus.wrap: wrap reads the annotation, a string under `from __future__ import
    # annotations`
    logging.basicConfig(level=logging.INFO)
    run_cli(lambda: print(json.dumps(calibrate(draccus.parse(CalibrateDropConfig)))))


if __name__ == "__main__":
    main()
