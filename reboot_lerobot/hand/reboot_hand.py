"""The real REBOOT hand as a LeRobot `Robot`: 16 Dynamixel finger motors, two OpenCV cameras and an arm.

Safety semantics (shared with the sim twin through `safety.check_action`):
- non-finite targets are refused before anything is written;
- targets beyond the joint limits (config limits intersected with the calibrated ranges) or the wrist
  workspace are clipped, logged once per call, and returned as sent;
- every `send_action` first reads the present positions; if the bus does not answer (a serial error or
  silence), `HandBusLostError` is raised before any goal is written. Nothing disables torque on that path,
  and the motors' Bus_Watchdog is set to 0 (off) at connect, so each motor keeps holding its last goal
  position for as long as it is powered. `disconnect()` after a lost bus only closes the port.
"""

from __future__ import annotations

import logging
from functools import cached_property

import numpy as np
from lerobot.cameras import make_cameras_from_configs
from lerobot.motors.dynamixel import DriveMode, OperatingMode
from lerobot.motors.motors_bus import MotorCalibration
from lerobot.robots import Robot
from lerobot.utils.decorators import check_if_already_connected, check_if_not_connected

from .arm import Arm, make_arm
from .bus import RadianDynamixelBus, hand_motors
from .config_reboot_hand import RebootHandConfig
from .constants import JOINT_LOWER, JOINT_UPPER, WRIST_LOWER, WRIST_UPPER
from .features import FINGER_JOINTS, JOINT_KEYS, WRIST_KEYS, action_features, observation_features
from .safety import CheckedAction, check_action

logger = logging.getLogger(__name__)


class HandBusLostError(ConnectionError):
    """The motor bus stopped answering mid-run; no new goal was written and the motors hold their last one."""


def square_resize(frame: np.ndarray, size: int) -> np.ndarray:
    """Centre-crop a camera frame to a square and resize it to (size, size, 3) uint8, like the sim renders."""
    import cv2

    h, w = frame.shape[:2]
    s = min(h, w)
    top, left = (h - s) // 2, (w - s) // 2
    crop = frame[top:top + s, left:left + s]
    if s != size:
        crop = cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA if s > size else cv2.INTER_LINEAR)
    return np.ascontiguousarray(crop, dtype=np.uint8)


def _limits(config: RebootHandConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Joint (lower, upper) and wrist (lower, upper) limits: the config's, or the hand's (`constants`) where
    unset."""
    given = (config.joint_lower, config.joint_upper, config.wrist_lower, config.wrist_upper)
    defaults = (JOINT_LOWER, JOINT_UPPER, WRIST_LOWER, WRIST_UPPER)
    return tuple(np.asarray(g if g is not None else d, dtype=np.float64)  # type: ignore[return-value]
                 for g, d in zip(given, defaults, strict=True))


class RebootHand(Robot):
    """`--robot.type=reboot_hand`: the D'Hand-like hand on an arm, in the toolkit's feature layout."""

    config_class = RebootHandConfig
    name = "reboot_hand"
    READ_RETRIES = 2  # a single corrupt status packet is noise; three silent tries in a row is a lost bus

    def __init__(self, config: RebootHandConfig, arm: Arm | None = None):
        super().__init__(config)
        self.config = config
        self.bus = RadianDynamixelBus(
            port=config.port,
            motors=hand_motors(config.motor_ids, config.motor_model),
            calibration=self.calibration,
        )
        self.cameras = make_cameras_from_configs(config.cameras)
        self.arm = arm if arm is not None else make_arm(config.arm)
        self._cfg_joint_lower, self._cfg_joint_upper, self.wrist_lower, self.wrist_upper = _limits(config)
        self._bus_lost = False
        self.last_clipped: dict[str, tuple[float, float]] = {}

    # --- features -------------------------------------------------------------------------------------------
    @cached_property
    def observation_features(self) -> dict:
        return observation_features(self.config.image_size, self.config.image_size)

    @cached_property
    def action_features(self) -> dict:
        return action_features()

    @property
    def is_connected(self) -> bool:
        return (self.bus.is_connected and self.arm.is_connected
                and all(cam.is_connected for cam in self.cameras.values()))

    @property
    def is_calibrated(self) -> bool:
        return self.bus.is_calibrated

    # --- limits ---------------------------------------------------------------------------------------------
    @property
    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) radians actually enforced: the config limits inside the calibrated ranges."""
        lo, hi = self._cfg_joint_lower, self._cfg_joint_upper
        if self.bus.calibration:
            cal_lo, cal_hi = self.bus.calibrated_limits()
            lo, hi = np.maximum(lo, cal_lo), np.minimum(hi, cal_hi)
        empty = [j for j, a, b in zip(FINGER_JOINTS, lo, hi, strict=True) if a > b]
        if empty:
            raise ValueError(
                f"joint limits and the calibrated ranges do not overlap for {empty}: recalibrate "
                f"(lerobot-calibrate --robot.type=reboot_hand) or fix joint_lower/joint_upper"
            )
        return lo, hi

    # --- connection and calibration -------------------------------------------------------------------------
    @check_if_already_connected
    def connect(self, calibrate: bool = True) -> None:
        self._bus_lost = False
        self.bus.connect()
        if not self.is_calibrated and calibrate:
            logger.info("No calibration file, or it differs from the motors: calibrating %s", self)
            self.calibrate()
        self.configure()
        self.arm.connect()
        for cam in self.cameras.values():
            cam.connect()
        logger.info("%s connected.", self)

    def calibrate(self) -> None:
        """Home every motor at the zero pose and record each joint's range (by hand, torque off)."""
        self.bus.disable_torque()
        if self.calibration:
            answer = input(
                f"Press ENTER to use the calibration file of id '{self.id}', or type 'c' and ENTER "
                f"to calibrate again: "
            )
            if answer.strip().lower() != "c":
                self._write_drive_modes(self.calibration)
                self.bus.write_calibration(self.calibration)
                return
        logger.info("Running calibration of %s", self)
        for motor in self.bus.motors:
            self.bus.write("Operating_Mode", motor, OperatingMode.POSITION.value)
        drive_modes = {
            m: (DriveMode.INVERTED if m in self.config.inverted_joints else DriveMode.NON_INVERTED).value
            for m in self.bus.motors
        }
        for motor, mode in drive_modes.items():
            self.bus.write("Drive_Mode", motor, mode)
        input(f"Put {self} in its zero pose (all fingers straight, every ADB joint centred, thumb straight "
              f"along the palm: the simulator's q = 0) and press ENTER...")
        homing = self.bus.set_half_turn_homings()
        print(
            "Move every joint through its entire range of motion. Recording positions. Press ENTER to stop..."
        )
        mins, maxes = self.bus.record_ranges_of_motion()
        self.calibration = {
            m: MotorCalibration(id=self.bus.motors[m].id, drive_mode=drive_modes[m], homing_offset=homing[m],
                                range_min=mins[m], range_max=maxes[m])
            for m in self.bus.motors
        }
        self.bus.write_calibration(self.calibration)
        self._save_calibration()
        print(f"Calibration saved to {self.calibration_fpath}")

    def _write_drive_modes(self, calibration: dict[str, MotorCalibration]) -> None:
        for motor, cal in calibration.items():
            self.bus.write("Drive_Mode", motor, cal.drive_mode)

    def configure(self) -> None:
        """Position mode, short return delay, watchdog off, goal = present (no jump), then torque on."""
        with self.bus.torque_disabled():
            self.bus.configure_motors()
            for motor in self.bus.motors:
                self.bus.write("Operating_Mode", motor, OperatingMode.POSITION.value)
                self.bus.write("Bus_Watchdog", motor, 0)
                if self.config.position_p_gain is not None:
                    self.bus.write("Position_P_Gain", motor, self.config.position_p_gain)
            present = self.bus.sync_read("Present_Position", normalize=False)
            if self.bus.calibration:  # a goal outside the position limits would be refused by the motor
                present = {
                    m: min(self.bus.calibration[m].range_max, max(self.bus.calibration[m].range_min, v))
                    for m, v in present.items()
                }
            self.bus.sync_write("Goal_Position", present, normalize=False)

    def setup_motors(self) -> None:
        for motor in reversed(self.bus.motors):
            input(f"Connect the controller board to the '{motor}' motor only and press ENTER.")
            self.bus.setup_motor(motor)
            print(f"'{motor}' motor id set to {self.bus.motors[motor].id}")

    # --- run ------------------------------------------------------------------------------------------------
    def _raise_if_lost(self) -> None:
        if self._bus_lost:
            raise HandBusLostError(
                f"{self}: the motor bus on '{self.config.port}' was lost earlier; the motors "
                f"hold their last goal. Check power and USB, then disconnect() and connect()."
            )

    def _read_joints(self, what: str) -> dict[str, float]:
        self._raise_if_lost()
        try:
            return self.bus.sync_read("Present_Position", num_retry=self.READ_RETRIES)
        except (ConnectionError, OSError) as e:
            self._bus_lost = True
            self._hold_arm()
            raise HandBusLostError(
                f"{self}: the Dynamixel bus on '{self.config.port}' stopped answering while {what} ({e}). "
                f"No new goal was written; torque stays on, so the motors hold their last goal position. "
                f"Check the motor power and the USB link, then disconnect() and connect() again."
            ) from e

    def _hold_arm(self) -> None:
        try:
            self.arm.hold()
        except Exception:  # the arm must not mask the bus error
            logger.exception("%s: could not hold the arm after the bus was lost", self)

    @check_if_not_connected
    def get_observation(self) -> dict:
        joints = self._read_joints("reading the joint positions")
        obs: dict = {f"{m}.pos": float(v) for m, v in joints.items()}
        obs.update({k: float(v) for k, v in zip(WRIST_KEYS, self.arm.wrist_position(), strict=True)})
        for name, cam in self.cameras.items():
            obs[name] = square_resize(cam.read_latest(), self.config.image_size)
        return obs

    @check_if_not_connected
    def send_action(self, action: dict) -> dict:
        """Clip, then write the joint goals in one SYNC_WRITE and move the wrist; returns what was sent."""
        lo, hi = self.joint_limits
        checked = check_action(action, lo, hi, self.wrist_lower, self.wrist_upper, who=str(self))
        present = self._read_joints("checking the bus before writing goals")  # raises before any write
        if self.config.max_relative_target is not None:
            self._cap_relative(checked, present)
        self.last_clipped = checked.clipped
        goals = {k.removesuffix(".pos"): v for k, v in checked.joints.items()}
        if goals:
            try:
                self.bus.sync_write("Goal_Position", goals)
            except (ConnectionError, OSError) as e:
                self._bus_lost = True
                self._hold_arm()
                raise HandBusLostError(
                    f"{self}: writing goals failed on '{self.config.port}' ({e}); the motors "
                    f"hold their previous goal."
                ) from e
        if checked.wrist is not None:
            sent = self.arm.move_wrist_to(np.array([checked.wrist[k] for k in WRIST_KEYS]))
            checked.wrist = {k: float(v) for k, v in zip(WRIST_KEYS, sent, strict=True)}
        return checked.sent()

    def _cap_relative(self, checked: CheckedAction, present: dict[str, float]) -> None:
        cap = float(self.config.max_relative_target)
        capped: list[str] = []
        for key in JOINT_KEYS:
            if key in checked.joints:
                now = present[key.removesuffix(".pos")]
                asked = checked.joints[key]
                sent = min(now + cap, max(now - cap, asked))
                if sent != asked:
                    checked.clipped[key] = (checked.clipped.get(key, (asked, sent))[0], sent)
                    checked.joints[key] = sent
                    capped.append(key)
        if capped:
            logger.warning("%s: capped %s to max_relative_target=%.3f rad from the present position", self,
                           capped, cap)

    @check_if_not_connected
    def disconnect(self) -> None:
        if self._bus_lost:
            # Torque stays on: the motors keep holding. Only release the port.
            self.bus.port_handler.closePort()
        else:
            self.bus.disconnect(self.config.disable_torque_on_disconnect)
        if self.arm.is_connected:
            self.arm.disconnect()
        for cam in self.cameras.values():
            if cam.is_connected:
                cam.disconnect()
        logger.info("%s disconnected.", self)
