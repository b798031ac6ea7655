"""Config of the real hand (`reboot_hand`), registered with LeRobot; its MuJoCo twin's is in
`reboot_lerobot.sim`.

`make_robot_from_config` strips "Config" from the class name and looks for the robot class in this module's
parent package (`reboot_lerobot.hand`), which exports `RebootHand`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig
from lerobot.cameras.opencv import OpenCVCameraConfig
from lerobot.robots import RobotConfig

from .arm import ArmConfig, SawyerArmConfig
from .features import CAMERAS, FINGER_JOINTS

SUPPORTED_MODELS = ("xm430-w350", "xc330-t288", "xc330-t181", "xl330-m288", "xl430-w250", "xm540-w270",
                    "xh540-w150", "xc430-w150", "xl330-m077")


def _default_cameras() -> dict[str, CameraConfig]:
    # Captured at 640x480 and centre-cropped + resized to image_size; the indices depend on the USB order.
    return {
        "overhead": OpenCVCameraConfig(index_or_path=0, fps=30, width=640, height=480),
        "palm": OpenCVCameraConfig(index_or_path=2, fps=30, width=640, height=480),
    }


def check_image_size(image_size: int) -> None:
    if not isinstance(image_size, int) or image_size < 16:
        raise ValueError(f"image_size must be an int >= 16 (pixels per side), got {image_size!r}")


def _check_vec(name: str, value: list[float] | None, n: int) -> None:
    if value is not None and len(value) != n:
        raise ValueError(f"{name} needs {n} values, got {len(value)}")
    if value is not None and not all(math.isfinite(float(v)) for v in value):
        raise ValueError(f"{name}={value} holds a non-finite value; give {n} finite numbers (or None: the "
                         "simulator's limits)")


def _check_bounds(low_name: str, low: list[float] | None, high_name: str, high: list[float] | None) -> None:
    if low is not None and high is not None and any(lo >= hi for lo, hi in zip(low, high, strict=True)):
        raise ValueError(f"{low_name} must be < {high_name} on every dimension; got {low} and {high}")


@RobotConfig.register_subclass("reboot_hand")
@dataclass
class RebootHandConfig(RobotConfig):
    # Serial port of the U2D2 / USB-RS485 adapter (`lerobot-find-port` finds it).
    port: str = "/dev/ttyUSB0"
    # Dynamixel ids, one per joint in FINGER_JOINTS order (ff_adb ... th_dip).
    motor_ids: list[int] = field(default_factory=lambda: list(range(1, 17)))
    # Dynamixel model of all 16 motors (the D'Hand uses XM430-W350 / XC330 class servos).
    motor_model: str = "xm430-w350"
    # Joints whose motor turns the other way (written to the Drive_Mode reverse bit at calibration).
    inverted_joints: list[str] = field(default_factory=list)
    # Joint limits (rad, FINGER_JOINTS order). None: the hand's (hand.constants), which the simulator uses
    # too. They are intersected with the ranges recorded at calibration.
    joint_lower: list[float] | None = None
    joint_upper: list[float] | None = None
    # Wrist workspace (m, world frame). None: hand.constants' WRIST_LOWER / WRIST_UPPER.
    wrist_lower: list[float] | None = None
    wrist_upper: list[float] | None = None
    # Largest joint move per action (rad); None: no cap.
    max_relative_target: float | None = None
    # Position P gain written to every motor at connect (None: leave the motor's value).
    position_p_gain: int | None = None
    # Side of the square camera frames (pixels), the same as the simulator's image_size.
    image_size: int = 128
    cameras: dict[str, CameraConfig] = field(default_factory=_default_cameras)
    arm: ArmConfig = field(default_factory=SawyerArmConfig)
    disable_torque_on_disconnect: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if len(self.motor_ids) != len(FINGER_JOINTS):
            raise ValueError(
                f"motor_ids has {len(self.motor_ids)} ids; give {len(FINGER_JOINTS)}, one per joint "
                f"in this order: {', '.join(FINGER_JOINTS)}"
            )
        if self.motor_model not in SUPPORTED_MODELS:
            raise ValueError(f"motor_model '{self.motor_model}' is not one of {SUPPORTED_MODELS}")
        unknown = sorted(set(self.inverted_joints) - set(FINGER_JOINTS))
        if unknown:
            raise ValueError(f"inverted_joints has unknown joints {unknown}; names are {list(FINGER_JOINTS)}")
        for name in ("joint_lower", "joint_upper"):
            _check_vec(name, getattr(self, name), len(FINGER_JOINTS))
        for name in ("wrist_lower", "wrist_upper"):
            _check_vec(name, getattr(self, name), 3)
        _check_bounds("joint_lower", self.joint_lower, "joint_upper", self.joint_upper)
        _check_bounds("wrist_lower", self.wrist_lower, "wrist_upper", self.wrist_upper)
        check_image_size(self.image_size)
        if sorted(self.cameras) != sorted(CAMERAS):
            raise ValueError(f"cameras must be exactly {list(CAMERAS)} (the sim twin has these two), "
                             f"got {sorted(self.cameras)}")
        if self.max_relative_target is not None and not (
                math.isfinite(self.max_relative_target) and self.max_relative_target > 0):
            raise ValueError(
                f"max_relative_target={self.max_relative_target} is invalid: it must be a finite number "
                "> 0 radians (or None for no cap)"
            )
