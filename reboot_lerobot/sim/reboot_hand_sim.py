"""The MuJoCo twin of the hand as a LeRobot `Robot` (`--robot.type=reboot_hand_sim`).

Same features and the same action checks as the real `reboot_hand`, so `lerobot-record` and the toolkit's
loops drive sim and real alike. One `send_action` is one 10 Hz control step of the simulator (50 x 2 ms),
which is what LeRobot's record loop expects between two observations. `simulator` gives loops ground truth
(object pose, success, drops) and lets them re-place the object (`reset()`).
"""

from __future__ import annotations

import contextlib
import logging
from functools import cached_property

import numpy as np
from lerobot.robots import Robot
from lerobot.utils.decorators import check_if_already_connected, check_if_not_connected

from reboot_lerobot.hand.features import (
    CAMERAS,
    FINGER_JOINTS,
    JOINT_KEYS,
    WRIST_KEYS,
    action_features,
    observation_features,
)
from reboot_lerobot.hand.safety import check_action
from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig

logger = logging.getLogger(__name__)


class SimCameraView:
    """One of the simulator's cameras seen like a LeRobot camera (`lerobot-record` sizes its image writers
    from `len(robot.cameras)`)."""

    def __init__(self, robot: RebootHandSim, name: str) -> None:
        self._robot, self.name = robot, name
        self.width = self.height = robot.config.image_size

    @property
    def is_connected(self) -> bool:
        return self._robot.is_connected

    def read(self) -> np.ndarray:
        return self._robot.simulator.render(self.name)

    read_latest = read


class RebootHandSim(Robot):
    config_class = RebootHandSimConfig
    name = "reboot_hand_sim"

    def __init__(self, config: RebootHandSimConfig):
        super().__init__(config)
        self.config = config
        self.simulator = None  # a reboot_lerobot.sim.simulator.HandSimulator once connected
        self.last_clipped: dict[str, tuple[float, float]] = {}
        self._limits: tuple[np.ndarray, ...] | None = None
        # The cameras `get_observation` renders: all of them unless a caller that reads none (an evaluation of
        # a state policy) narrows it for a while; `cameras_rendered` does so and restores it.
        self.render_cameras: tuple[str, ...] = tuple(CAMERAS)
        self._joint_target = np.zeros(len(FINGER_JOINTS))
        self.cameras = {name: SimCameraView(self, name) for name in CAMERAS}

    @cached_property
    def observation_features(self) -> dict:
        return observation_features(self.config.image_size, self.config.image_size)

    @cached_property
    def action_features(self) -> dict:
        return action_features()

    @property
    def is_connected(self) -> bool:
        return self.simulator is not None

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """Nothing to calibrate: the simulator's joints are in radians by construction."""

    def configure(self) -> None:
        """Nothing to configure beyond the config given at construction."""

    @check_if_already_connected
    def connect(self, calibrate: bool = True) -> None:
        from reboot_lerobot.sim import simulator as sim

        if self.config.object not in sim.OBJECTS:
            raise ValueError(f"robot.object '{self.config.object}' is not one of {sim.OBJECTS}")
        # The simulator starts with the object in the palm, drawn from its own seeded generator.
        self.simulator = sim.HandSimulator(object_name=self.config.object, image_size=self.config.image_size,
                                           cameras=CAMERAS, render=True, seed=self.config.seed)
        self._limits = tuple(np.asarray(v, dtype=np.float64)
                             for v in (sim.JOINT_LOWER, sim.JOINT_UPPER, sim.WRIST_LOWER, sim.WRIST_UPPER))
        if self.config.start == "palm":
            self._joint_target = self._present_targets()
        else:
            self.reset()
        logger.info("%s connected (object %s, start %s).", self, self.config.object, self.config.start)

    @check_if_not_connected
    def reset(self, start: str | None = None, yaw: float | None = None,
              rng: np.random.Generator | None = None, x_offset: float = 0.0) -> None:
        """Re-place the object: in the palm (in-hand start; at `yaw` if given, `x_offset` m from the rest
        point toward the fingers) or anywhere on the table (pick-up start). `rng`: the draws' generator (None:
        the simulator's own)."""
        start = start or self.config.start
        if start == "palm":
            self.simulator.reset_in_palm(rng, yaw=yaw, x_offset=x_offset)
        elif start == "table":
            self.simulator.reset_on_table(rng)
        else:
            raise ValueError(f"start must be 'palm' or 'table', got '{start}'")
        self._joint_target = self._present_targets()

    def _present_targets(self) -> np.ndarray:
        # The position servos' present set-points (the simulator's actuator controls), not the joint angles:
        # a partial action must not change the grip of the joints it leaves out.
        return np.array(self.simulator.data.ctrl[: len(FINGER_JOINTS)], dtype=np.float64)

    @check_if_not_connected
    def get_observation(self) -> dict:
        q = np.asarray(self.simulator.joint_positions(), dtype=np.float64)
        w = np.asarray(self.simulator.wrist_position(), dtype=np.float64)
        obs: dict = {k: float(v) for k, v in zip(JOINT_KEYS, q, strict=True)}
        obs.update({k: float(v) for k, v in zip(WRIST_KEYS, w, strict=True)})
        for cam in self.render_cameras:
            obs[cam] = self.simulator.render(cam)
        return obs

    @contextlib.contextmanager
    def cameras_rendered(self, cameras: tuple[str, ...]):
        """Render only `cameras` inside the block (the others are absent from observations), then all
        again."""
        unknown = set(cameras) - set(CAMERAS)
        if unknown:
            raise ValueError(f"cameras {sorted(unknown)} are not this robot's; it has {list(CAMERAS)}")
        before, self.render_cameras = self.render_cameras, tuple(cameras)
        try:
            yield self
        finally:
            self.render_cameras = before

    @check_if_not_connected
    def send_action(self, action: dict) -> dict:
        """Clip, set the joint (and wrist) targets, and advance one control step; returns what was sent."""
        jl, ju, wl, wu = self._limits
        checked = check_action(action, jl, ju, wl, wu, who=str(self))
        self.last_clipped = checked.clipped
        if checked.joints:
            # Joints not in the action keep their previous target.
            for i, j in enumerate(FINGER_JOINTS):
                if f"{j}.pos" in checked.joints:
                    self._joint_target[i] = checked.joints[f"{j}.pos"]
            self.simulator.set_joint_targets(self._joint_target.copy())
        if checked.wrist is not None:
            self.simulator.set_wrist_target(np.array([checked.wrist[k] for k in WRIST_KEYS]))
        self.simulator.step()
        return checked.sent()

    @check_if_not_connected
    def disconnect(self) -> None:
        self.simulator.close()
        self.simulator = None
        logger.info("%s disconnected.", self)
