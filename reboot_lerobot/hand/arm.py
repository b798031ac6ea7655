"""The arm that carries the hand, behind one small interface: move the wrist to an end-effector position.

The hand's actions only ever give a wrist position (world frame, metres; orientation is fixed by the setup),
so an arm driver needs five calls. `SawyerArm` drives a Rethink Sawyer through ROS (`intera_interface`,
imported only when connecting, since it is not on PyPI); `FixedArm` is a hand bolted to a stand, whose wrist
never moves. Pick one with `--robot.arm.type=sawyer|fixed`.
"""

from __future__ import annotations

import abc
import logging
from dataclasses import dataclass, field

import draccus
import numpy as np

logger = logging.getLogger(__name__)

INSTALL_INTERA = (
    "The Sawyer arm driver needs ROS (rospy, geometry_msgs) and Rethink's intera SDK (intera_interface), "
    "which "
    "are not on PyPI: build intera_sdk (https://github.com/RethinkRobotics/intera_sdk; the official release "
    "targets ROS Melodic / Python 2.7, so use a Python 3 port on ROS Noetic) in a catkin workspace and "
    "source "
    "`devel/setup.bash` (and run `intera.sh`) in the shell that starts this program, so that `import rospy, "
    "intera_interface` works in this Python. For a hand on a fixed stand use --robot.arm.type=fixed instead."
)


@dataclass
class ArmConfig(draccus.ChoiceRegistry, abc.ABC):
    @property
    def type(self) -> str:
        return self.get_choice_name(self.__class__)


@ArmConfig.register_subclass("fixed")
@dataclass
class FixedArmConfig(ArmConfig):
    # Where the wrist is, in the world frame (x to the wall, y left, z up), metres.
    wrist_position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.25])


@ArmConfig.register_subclass("sawyer")
@dataclass
class SawyerArmConfig(ArmConfig):
    limb: str = "right"
    tip_name: str = "right_hand"
    node_name: str = "reboot_hand_arm"
    # World origin expressed in the Sawyer base frame (the base frame's axes are taken parallel to the
    # world's).
    world_origin_in_base: list[float] = field(default_factory=lambda: [0.65, 0.0, 0.0])
    # Fixed wrist orientation (quaternion x, y, z, w in the base frame); None: keep the one found at connect.
    orientation_xyzw: list[float] | None = None
    # Joint speed as a fraction of the maximum (intera `set_joint_position_speed`).
    speed_ratio: float = 0.2


class Arm(abc.ABC):
    """Moves the wrist to end-effector positions in the world frame."""

    @property
    @abc.abstractmethod
    def is_connected(self) -> bool: ...

    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def move_wrist_to(self, xyz: np.ndarray) -> np.ndarray:
        """Command the wrist towards `xyz` without blocking; returns the target actually commanded."""

    @abc.abstractmethod
    def wrist_position(self) -> np.ndarray:
        """The wrist's measured position (3,), metres, world frame."""

    @abc.abstractmethod
    def hold(self) -> None:
        """Stop and hold the present pose (used when the hand's bus is lost)."""

    @abc.abstractmethod
    def disconnect(self) -> None: ...


class FixedArm(Arm):
    """A hand on a fixed mount: the wrist stays where the config says; wrist targets are not executed."""

    def __init__(self, config: FixedArmConfig) -> None:
        if len(config.wrist_position) != 3:
            raise ValueError(
                f"arm.wrist_position needs 3 values (x, y, z in metres), got {config.wrist_position}"
            )
        self._xyz = np.asarray(config.wrist_position, dtype=np.float64)
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        self._connected = True

    def move_wrist_to(self, xyz: np.ndarray) -> np.ndarray:
        return self._xyz.copy()  # what is "sent" is where the wrist is: the mount cannot move

    def wrist_position(self) -> np.ndarray:
        return self._xyz.copy()

    def hold(self) -> None:
        pass

    def disconnect(self) -> None:
        self._connected = False


class SawyerArm(Arm):
    """Sawyer through `intera_interface.Limb`: IK on the wrist pose, then non-blocking joint targets."""

    def __init__(self, config: SawyerArmConfig) -> None:
        if len(config.world_origin_in_base) != 3:
            raise ValueError("arm.world_origin_in_base needs 3 values (x, y, z in metres)")
        if config.orientation_xyzw is not None and len(config.orientation_xyzw) != 4:
            raise ValueError("arm.orientation_xyzw needs 4 values (x, y, z, w)")
        self.config = config
        self._origin = np.asarray(config.world_origin_in_base, dtype=np.float64)
        self._limb = None
        self._orientation = None
        self._modules: dict = {}

    @property
    def is_connected(self) -> bool:
        return self._limb is not None

    def connect(self) -> None:
        try:
            import intera_interface
            import rospy
            from geometry_msgs.msg import Point, Pose, Quaternion
        except ImportError as e:
            raise ImportError(f"{INSTALL_INTERA} (import failed: {e})") from e
        self._modules = {"Pose": Pose, "Point": Point, "Quaternion": Quaternion}
        if not rospy.core.is_initialized():
            rospy.init_node(self.config.node_name, anonymous=True, disable_signals=True)
        limb = intera_interface.Limb(self.config.limb)
        limb.set_joint_position_speed(self.config.speed_ratio)
        if self.config.orientation_xyzw is not None:
            self._orientation = Quaternion(*self.config.orientation_xyzw)
        else:
            self._orientation = limb.endpoint_pose()["orientation"]
        self._limb = limb

    def _limb_or_raise(self):
        if self._limb is None:
            raise ConnectionError("SawyerArm is not connected; call connect() first")
        return self._limb

    def move_wrist_to(self, xyz: np.ndarray) -> np.ndarray:
        limb = self._limb_or_raise()
        target = np.asarray(xyz, dtype=np.float64) + self._origin
        pose = self._modules["Pose"](position=self._modules["Point"](*target), orientation=self._orientation)
        # Seeding IK with the present joints keeps successive solutions on the same arm configuration.
        joints = limb.ik_request(pose, end_point=self.config.tip_name, joint_seed=limb.joint_angles())
        if not joints:
            logger.warning("Sawyer IK found no solution for wrist %s; holding the present pose", xyz)
            self.hold()
            return self.wrist_position()
        limb.set_joint_positions(joints)
        return np.asarray(xyz, dtype=np.float64).copy()

    def wrist_position(self) -> np.ndarray:
        p = self._limb_or_raise().endpoint_pose()["position"]
        return np.array([p.x, p.y, p.z], dtype=np.float64) - self._origin

    def hold(self) -> None:
        limb = self._limb_or_raise()
        limb.set_joint_positions(limb.joint_angles())

    def disconnect(self) -> None:
        if self._limb is not None:
            self.hold()
        self._limb = None


def make_arm(config: ArmConfig) -> Arm:
    if isinstance(config, FixedArmConfig):
        return FixedArm(config)
    if isinstance(config, SawyerArmConfig):
        return SawyerArm(config)
    raise ValueError(f"unknown arm type {type(config).__name__}; use arm.type=fixed or arm.type=sawyer")
