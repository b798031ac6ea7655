"""The hand's Dynamixel bus: LeRobot's `DynamixelMotorsBus`, normalised to radians about the zero pose.

LeRobot's norm modes (`RANGE_M100_100`, `RANGE_0_100`, `DEGREES`) all centre on the middle of the recorded
range, but a finger's zero (straight, ADB centred: the simulator's q = 0) is not the middle of its range. The
calibration therefore homes each motor so that the zero pose reads half a turn (2047, LeRobot's
`set_half_turn_homings`), and this bus maps ``rad = (raw - 2047) * 2 pi / 4096``. Reading and writing
`Present_Position` / `Goal_Position` through the bus (`sync_read`, `sync_write`) is then in the same radians
as the robot's `<joint>.pos` features, so LeRobot tools that talk to `robot.bus` directly see consistent
units. Direction is set in hardware (the `Drive_Mode` reverse bit), as LeRobot does for Dynamixel
(`apply_drive_mode` is False).
"""

from __future__ import annotations

import math

import numpy as np
from lerobot.motors import Motor, MotorNormMode
from lerobot.motors.dynamixel import DynamixelMotorsBus

from .features import FINGER_JOINTS


class RadianDynamixelBus(DynamixelMotorsBus):
    """A `DynamixelMotorsBus` whose normalised positions are radians (see the module docstring)."""

    def _zero(self, motor: str) -> int:
        return (self.model_resolution_table[self.motors[motor].model] - 1) // 2

    def _rad_per_step(self, motor: str) -> float:
        return 2.0 * math.pi / self.model_resolution_table[self.motors[motor].model]

    def _require_calibration(self) -> None:
        if not self.calibration:
            raise RuntimeError(f"{self} has no calibration registered: run `lerobot-calibrate "
                               f"--robot.type=reboot_hand` (or robot.calibrate()) first.")

    def _normalize(self, ids_values: dict[int, int]) -> dict[int, float]:
        self._require_calibration()
        out = {}
        for id_, raw in ids_values.items():
            motor = self._id_to_name(id_)
            out[id_] = (raw - self._zero(motor)) * self._rad_per_step(motor)
        return out

    def _unnormalize(self, ids_values: dict[int, float]) -> dict[int, int]:
        self._require_calibration()
        out = {}
        for id_, rad in ids_values.items():
            motor = self._id_to_name(id_)
            cal = self.calibration[motor]
            raw = int(round(float(rad) / self._rad_per_step(motor))) + self._zero(motor)
            out[id_] = min(cal.range_max, max(cal.range_min, raw))  # last guard: never outside the limits
        return out

    def raw_to_rad(self, motor: str, raw: int) -> float:
        return (raw - self._zero(motor)) * self._rad_per_step(motor)

    def calibrated_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-joint (lower, upper) radians of the recorded ranges, in `self.motors` order."""
        self._require_calibration()
        lo = [self.raw_to_rad(m, self.calibration[m].range_min) for m in self.motors]
        hi = [self.raw_to_rad(m, self.calibration[m].range_max) for m in self.motors]
        return np.array(lo), np.array(hi)


def hand_motors(ids: list[int], model: str) -> dict[str, Motor]:
    """The 16 finger motors, named by `FINGER_JOINTS` in that order."""
    if len(ids) != len(FINGER_JOINTS):
        raise ValueError(f"motor_ids has {len(ids)} ids; the hand has {len(FINGER_JOINTS)} motors, one per "
                         f"joint in this order: {', '.join(FINGER_JOINTS)}")
    if len(set(ids)) != len(ids):
        raise ValueError(f"motor_ids has duplicates: {ids}")
    # DEGREES is the angle-like mode (no clamping to a 0-100 range); RadianDynamixelBus turns it into radians.
    return {name: Motor(i, model, MotorNormMode.DEGREES) for name, i in zip(FINGER_JOINTS, ids, strict=True)}

