"""The real `reboot_hand` robot on an emulated Dynamixel chain: every byte goes through the real SDK code."""

from __future__ import annotations

import logging
import math
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from fakes.dynamixel_emulator import (
    DRIVE_MODE,
    GOAL_POSITION,
    HOMING_OFFSET,
    TORQUE_ENABLE,
    EmulatedChain,
    emulated_port,
)
from lerobot.cameras import Camera
from lerobot.cameras.opencv import OpenCVCameraConfig

import reboot_lerobot.hand.reboot_hand as reboot_hand_mod
from reboot_lerobot.hand import (
    FixedArmConfig,
    HandBusLostError,
    RebootHand,
    RebootHandConfig,
    SawyerArm,
    SawyerArmConfig,
    UnsafeActionError,
)
from reboot_lerobot.hand import protocol2 as p2
from reboot_lerobot.hand.arm import Arm
from reboot_lerobot.hand.features import ACTION_KEYS, FINGER_JOINTS, JOINT_KEYS, STATE_KEYS

PORT = "/dev/emulated-hand"
K = 4096 / (2 * math.pi)  # encoder steps per radian
# Joint limits the tests give explicitly (the default comes from the simulator; see test_hand_sim.py).
LOWER = [-0.4] * 16
UPPER = [1.5] * 16
WRIST_LO, WRIST_HI = [-0.2, -0.2, 0.1], [0.2, 0.2, 0.4]
# What the "person calibrating" does: zero pose at arbitrary shaft positions, then each joint's range (rad).
ZERO_ACTUAL = [1500 + 23 * i for i in range(16)]
RANGE_RAD = [(-0.5 - 0.01 * i, 1.6 + 0.01 * i) for i in range(16)]
INVERTED = ["ff_mcp", "th_pip"]


class FakeCamera(Camera):
    """A camera that returns a fixed 480x640 gradient frame, standing in for an OpenCV device."""

    def __init__(self, config: OpenCVCameraConfig) -> None:
        super().__init__(config)
        self.config = config
        self._connected = False
        yy, xx = np.mgrid[0:config.height, 0:config.width]
        self.frame = np.stack([xx % 256, yy % 256, np.full_like(xx, config.index_or_path)], -1).astype(
            np.uint8
        )

    @property
    def is_connected(self) -> bool:
        return self._connected

    @staticmethod
    def find_cameras() -> list:
        return []

    def connect(self, warmup: bool = True) -> None:
        self._connected = True

    def read(self) -> np.ndarray:
        return self.frame

    def async_read(self, timeout_ms: float = 200) -> np.ndarray:
        return self.frame

    def read_latest(self, max_age_ms: int = 500) -> np.ndarray:
        return self.frame

    def disconnect(self) -> None:
        self._connected = False


class RecordingArm(Arm):
    """An arm that records the calls it gets (the hand's arm interface seen from the robot)."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []
        self.xyz = np.array([0.0, 0.0, 0.25])
        self._on = False

    @property
    def is_connected(self) -> bool:
        return self._on

    def connect(self) -> None:
        self._on = True
        self.calls.append(("connect",))

    def move_wrist_to(self, xyz):
        self.calls.append(("move", tuple(np.round(xyz, 6))))
        self.xyz = np.asarray(xyz, float)
        return self.xyz.copy()

    def wrist_position(self):
        return self.xyz.copy()

    def hold(self) -> None:
        self.calls.append(("hold",))

    def disconnect(self) -> None:
        self._on = False
        self.calls.append(("disconnect",))


@pytest.fixture(autouse=True)
def fake_cameras(monkeypatch):
    made: dict = {}

    def make(configs):
        made.update({k: FakeCamera(c) for k, c in configs.items()})
        return dict(made)

    monkeypatch.setattr(reboot_hand_mod, "make_cameras_from_configs", make)
    return made


def place(chain: EmulatedChain, dxl_id: int, present_raw: int) -> None:
    """Back-drive motor `dxl_id` until it reads `present_raw` (torque must be off, as by hand)."""
    m = chain.motors[dxl_id]
    sign = -1 if m.table[DRIVE_MODE] & 1 else 1
    m.move_by_hand(sign * (present_raw - m.reg(HOMING_OFFSET, 4, signed=True)))


def make_config(tmp_path: Path, **kw) -> RebootHandConfig:
    base = dict(port=PORT, id="hand0", calibration_dir=tmp_path / "calib", inverted_joints=INVERTED,
                joint_lower=LOWER, joint_upper=UPPER, wrist_lower=WRIST_LO, wrist_upper=WRIST_HI)
    base.update(kw)
    return RebootHandConfig(**base)


def run_calibration(monkeypatch, chain: EmulatedChain) -> None:
    """Answer the calibration prompts and move the joints like a person would."""

    def fake_input(prompt: str = "") -> str:
        if "zero pose" in prompt:
            for i, m in chain.motors.items():
                m.move_by_hand(ZERO_ACTUAL[i - 1] * (-1 if m.table[DRIVE_MODE] & 1 else 1))
        return ""

    steps = iter(["min", "max", "done"])

    def fake_enter() -> bool:
        step = next(steps)
        if step == "done":
            return True
        for i in chain.motors:
            lo, hi = RANGE_RAD[i - 1]
            place(chain, i, 2047 + round((lo if step == "min" else hi) * K))
        return False

    monkeypatch.setattr("builtins.input", fake_input)
    monkeypatch.setattr("lerobot.motors.motors_bus.enter_pressed", fake_enter)


@pytest.fixture
def chain():
    c = EmulatedChain(list(range(1, 17)), model="xm430-w350")
    with emulated_port(PORT, c):
        yield c


@pytest.fixture
def hand(chain, tmp_path, monkeypatch):
    run_calibration(monkeypatch, chain)
    arm = RecordingArm()
    robot = RebootHand(make_config(tmp_path), arm=arm)
    robot.connect()
    yield robot
    if robot.is_connected:
        robot.disconnect()


def full_action(q: list[float], wrist=(0.0, 0.05, 0.3)) -> dict[str, float]:
    return dict(zip(ACTION_KEYS, [*q, *wrist], strict=True))


def test_features_match_the_contract(tmp_path) -> None:
    robot = RebootHand(make_config(tmp_path, arm=FixedArmConfig()))
    assert list(robot.action_features) == list(ACTION_KEYS)
    floats = [k for k, v in robot.observation_features.items() if v is float]
    assert floats == list(STATE_KEYS)
    assert robot.observation_features["overhead"] == (128, 128, 3)
    assert robot.observation_features["palm"] == (128, 128, 3)
    assert list(robot.bus.motors) == list(FINGER_JOINTS)


def test_config_errors_name_the_field(tmp_path) -> None:
    with pytest.raises(ValueError, match="motor_ids has 3 ids"):
        make_config(tmp_path, motor_ids=[1, 2, 3])
    with pytest.raises(ValueError, match="motor_model"):
        make_config(tmp_path, motor_model="ax12")
    with pytest.raises(ValueError, match="inverted_joints has unknown"):
        make_config(tmp_path, inverted_joints=["pinky"])
    with pytest.raises(ValueError, match="cameras must be exactly"):
        make_config(
            tmp_path, cameras={"front": OpenCVCameraConfig(index_or_path=0, fps=30, width=64, height=64)}
        )
    with pytest.raises(ValueError, match="joint_lower needs 16"):
        make_config(tmp_path, joint_lower=[0.0])


def test_default_config_uses_opencv_overhead_and_palm() -> None:
    cfg = RebootHandConfig()
    assert set(cfg.cameras) == {"overhead", "palm"}
    assert all(isinstance(c, OpenCVCameraConfig) for c in cfg.cameras.values())
    assert cfg.arm.type == "sawyer" and cfg.motor_ids == list(range(1, 17))


def test_calibration_round_trip(chain, tmp_path, monkeypatch) -> None:
    run_calibration(monkeypatch, chain)
    robot = RebootHand(make_config(tmp_path), arm=RecordingArm())
    robot.connect()
    cal_file = tmp_path / "calib" / "hand0.json"
    assert cal_file.is_file()
    for name, i in zip(FINGER_JOINTS, range(1, 17), strict=True):
        cal = robot.calibration[name]
        lo, hi = RANGE_RAD[i - 1]
        assert cal.range_min == 2047 + round(lo * K) and cal.range_max == 2047 + round(hi * K)
        assert cal.drive_mode == (1 if name in INVERTED else 0)
        m = chain.motors[i]
        assert m.reg(HOMING_OFFSET, 4, signed=True) == cal.homing_offset
        assert m.table[DRIVE_MODE] == cal.drive_mode
        assert m.table[TORQUE_ENABLE] == 1  # configured and holding
    # The last pose recorded was each joint's maximum: the observation reads it back in radians.
    obs = robot.get_observation()
    for i, key in enumerate(JOINT_KEYS):
        assert obs[key] == pytest.approx(RANGE_RAD[i][1], abs=1.0 / K)
    # Limits enforced = config limits inside the calibrated ranges.
    lo, hi = robot.joint_limits
    assert np.allclose(lo, LOWER) and np.allclose(hi, UPPER)
    robot.disconnect()
    assert all(m.table[TORQUE_ENABLE] == 0 for m in chain.motors.values())  # disable_torque_on_disconnect

    # Reconnect with the saved file: the motors match it, so no prompt at all.
    monkeypatch.setattr("builtins.input", lambda *_: pytest.fail("no calibration prompt expected"))
    again = RebootHand(make_config(tmp_path), arm=RecordingArm())
    assert again.calibration == robot.calibration
    again.connect()
    assert again.is_calibrated
    again.disconnect()

    # Motors that lost their settings (replaced or reset): ENTER writes the file's calibration back.
    for m in chain.motors.values():
        m.table[HOMING_OFFSET:HOMING_OFFSET + 4] = p2.le_bytes(0, 4)
        m.table[DRIVE_MODE] = 0
    answers = []
    monkeypatch.setattr("builtins.input", lambda prompt="": answers.append(prompt) or "")
    third = RebootHand(make_config(tmp_path), arm=RecordingArm())
    third.connect()
    assert len(answers) == 1 and "use the calibration file" in answers[0]
    assert third.is_calibrated
    assert all(m.table[DRIVE_MODE] == (1 if n in INVERTED else 0)
               for n, m in zip(FINGER_JOINTS, chain.motors.values(), strict=True))
    third.disconnect()


def test_observation_is_radians_and_square_images(hand, chain) -> None:
    obs = hand.get_observation()
    assert set(obs) == set(hand.observation_features)
    for cam in ("overhead", "palm"):
        img = obs[cam]
        assert img.shape == (128, 128, 3) and img.dtype == np.uint8
    # Centre crop of the 640x480 frame to 480x480 (x from 80), area-resized: the first pixel averages x 80-83.
    assert 80 <= obs["overhead"][0, 0, 0] <= 83 and obs["palm"][0, 0, 2] == 2
    assert (obs["wrist.x"], obs["wrist.y"], obs["wrist.z"]) == (0.0, 0.0, 0.25)


def goal_frame(raw: list[int]) -> bytes:
    params = p2.le_bytes(GOAL_POSITION, 2) + p2.le_bytes(4, 2)
    for i, r in zip(range(1, 17), raw, strict=True):
        params += bytes([i]) + p2.le_bytes(r, 4)
    return p2.build_packet(p2.BROADCAST_ID, p2.SYNC_WRITE, params)


def test_send_action_writes_exact_goal_bytes(hand, chain) -> None:
    q = [0.1 * (i % 5) - 0.1 for i in range(16)]
    sent = hand.send_action(full_action(q))
    raw = [2047 + round(v * K) for v in q]
    assert chain.writes_to(GOAL_POSITION)[-1] == p2.parse_packet(goal_frame(raw))
    assert goal_frame(raw) in chain.wire
    assert [chain.motors[i].goal for i in range(1, 17)] == raw
    assert [sent[k] for k in JOINT_KEYS] == pytest.approx(q)
    assert hand.arm.calls[-1] == ("move", (0.0, 0.05, 0.3))
    obs = hand.get_observation()  # the emulated servos track at once
    assert [obs[k] for k in JOINT_KEYS] == pytest.approx(q, abs=1.0 / K)


def test_out_of_limit_targets_are_clipped_and_reported(hand, chain, caplog) -> None:
    q = [0.2] * 16
    q[1], q[5] = 3.0, -2.0  # ff_mcp above its limit, mf_mcp below
    with caplog.at_level(logging.WARNING, logger="reboot_lerobot.hand.safety"):
        sent = hand.send_action(full_action(q, wrist=(0.5, 0.0, 0.3)))
    warnings = [r for r in caplog.records if r.name == "reboot_lerobot.hand.safety"]
    assert len(warnings) == 1 and "ff_mcp.pos" in warnings[0].message and "wrist.x" in warnings[0].message
    assert sent["ff_mcp.pos"] == UPPER[1] and sent["mf_mcp.pos"] == LOWER[5] and sent["wrist.x"] == 0.2
    assert set(hand.last_clipped) == {"ff_mcp.pos", "mf_mcp.pos", "wrist.x"}
    assert chain.motors[2].goal == 2047 + round(UPPER[1] * K)
    assert chain.motors[6].goal == 2047 + round(LOWER[5] * K)


def test_max_relative_target_caps_the_step(chain, tmp_path, monkeypatch) -> None:
    run_calibration(monkeypatch, chain)
    robot = RebootHand(make_config(tmp_path, max_relative_target=0.1), arm=RecordingArm())
    robot.connect()
    now = robot.get_observation()["th_dip.pos"]
    sent = robot.send_action({"th_dip.pos": now - 1.0})
    assert sent == {"th_dip.pos": pytest.approx(now - 0.1, abs=1e-9)}
    robot.disconnect()


def test_nan_action_is_refused_and_nothing_is_sent(hand, chain) -> None:
    n_frames = len(chain.wire)
    q = [0.0] * 16
    q[3] = float("nan")
    with pytest.raises(UnsafeActionError, match=r"non-finite.*ff_dip.pos=nan.*nothing was sent"):
        hand.send_action(full_action(q))
    with pytest.raises(UnsafeActionError, match="wrist.z=inf"):
        hand.send_action(full_action([0.0] * 16, wrist=(0.0, 0.0, float("inf"))))
    with pytest.raises(UnsafeActionError, match="unknown action keys"):
        hand.send_action({"gripper.pos": 1.0})
    with pytest.raises(UnsafeActionError, match="needs all of"):
        hand.send_action({"wrist.x": 0.0})
    assert len(chain.wire) == n_frames
    assert ("move", (0.0, 0.0, math.inf)) not in hand.arm.calls


def test_silent_bus_raises_and_leaves_motors_holding(hand, chain) -> None:
    hand.send_action(full_action([0.3] * 16))
    goals = [m.goal for m in chain.motors.values()]
    chain.silent = True
    mark, n_arm = len(chain.wire), len(hand.arm.calls)
    with pytest.raises(HandBusLostError, match="stopped answering.*No new goal was written.*hold") as err:
        hand.send_action(full_action([0.6] * 16))
    assert isinstance(err.value, ConnectionError)
    after = [p2.parse_packet(f) for f in chain.wire[mark:]]
    assert after and all(p.instruction == p2.SYNC_READ for p in after)  # only the health-check reads
    assert hand.arm.calls[n_arm:] == [("hold",)]  # the arm is stopped too, and not moved
    with pytest.raises(HandBusLostError, match="lost earlier"):
        hand.get_observation()
    mark = len(chain.wire)
    hand.disconnect()
    assert chain.wire[mark:] == []  # disconnect after a lost bus writes nothing: torque is not disabled
    assert all(m.table[TORQUE_ENABLE] == 1 for m in chain.motors.values())
    assert [m.goal for m in chain.motors.values()] == goals


def test_observation_on_a_silent_bus_raises(hand, chain) -> None:
    chain.silent = True
    with pytest.raises(HandBusLostError, match="reading the joint positions"):
        hand.get_observation()


def test_missing_port_gives_lerobots_connection_error(tmp_path) -> None:
    robot = RebootHand(make_config(tmp_path, port="/dev/does-not-exist-reboot"), arm=RecordingArm())
    with pytest.raises(ConnectionError, match="Could not connect on port"):
        robot.connect()


def test_fixed_arm_reports_its_mount_as_the_wrist(chain, tmp_path, monkeypatch) -> None:
    run_calibration(monkeypatch, chain)
    robot = RebootHand(make_config(tmp_path, arm=FixedArmConfig(wrist_position=[0.01, 0.02, 0.3])))
    robot.connect()
    sent = robot.send_action(full_action([0.0] * 16, wrist=(0.1, 0.1, 0.2)))
    assert (sent["wrist.x"], sent["wrist.y"], sent["wrist.z"]) == (0.01, 0.02, 0.3)
    assert robot.get_observation()["wrist.z"] == 0.3
    robot.disconnect()


def test_sawyer_arm_without_ros_names_the_install(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "intera_interface", None)  # import fails as on a machine without ROS
    with pytest.raises(ImportError, match="intera_sdk.*Python 3 port.*catkin.*arm.type=fixed"):
        SawyerArm(SawyerArmConfig()).connect()


def test_sawyer_arm_drives_intera_limb(monkeypatch) -> None:
    """The Sawyer path against stand-ins of rospy / intera_interface / geometry_msgs with the same calls."""
    calls: list = []

    class Point:
        def __init__(self, x=0.0, y=0.0, z=0.0):
            self.x, self.y, self.z = x, y, z

    class Quaternion:
        def __init__(self, x=0.0, y=0.0, z=0.0, w=1.0):
            self.x, self.y, self.z, self.w = x, y, z, w

    class Pose:
        def __init__(self, position=None, orientation=None):
            self.position, self.orientation = position, orientation

    class Limb:
        def __init__(self, name):
            calls.append(("limb", name))
            self.pos = Point(0.65, 0.0, 0.25)

        def set_joint_position_speed(self, s):
            calls.append(("speed", s))

        def endpoint_pose(self):
            return {"position": self.pos, "orientation": Quaternion(0, 1, 0, 0)}

        def ik_request(self, pose, end_point="right_hand", joint_seed=None):
            assert joint_seed == {"right_j0": 0.0}
            calls.append(
                ("ik", round(pose.position.x, 6), round(pose.position.y, 6), pose.position.z, end_point)
            )
            return {"right_j0": 0.1} if pose.position.z > 0 else False

        def set_joint_positions(self, joints):
            calls.append(("set", dict(joints)))

        def joint_angles(self):
            return {"right_j0": 0.0}

    rospy = types.SimpleNamespace(core=types.SimpleNamespace(is_initialized=lambda: False),
                                  init_node=lambda *a, **k: calls.append(("init", a[0])))
    msgs = types.ModuleType("geometry_msgs.msg")
    msgs.Point, msgs.Pose, msgs.Quaternion = Point, Pose, Quaternion
    monkeypatch.setitem(sys.modules, "rospy", rospy)
    monkeypatch.setitem(sys.modules, "intera_interface", types.SimpleNamespace(Limb=Limb))
    monkeypatch.setitem(sys.modules, "geometry_msgs", types.ModuleType("geometry_msgs"))
    monkeypatch.setitem(sys.modules, "geometry_msgs.msg", msgs)

    arm = SawyerArm(SawyerArmConfig(world_origin_in_base=[0.65, 0.0, 0.0]))
    arm.connect()
    assert ("init", "reboot_hand_arm") in calls and ("limb", "right") in calls
    assert np.allclose(arm.wrist_position(), [0.0, 0.0, 0.25])
    assert np.allclose(arm.move_wrist_to(np.array([0.05, -0.02, 0.3])), [0.05, -0.02, 0.3])
    assert ("ik", 0.7, -0.02, 0.3, "right_hand") in calls and calls[-1] == ("set", {"right_j0": 0.1})
    # No IK solution: hold, and report the present wrist position as what was commanded.
    assert np.allclose(arm.move_wrist_to(np.array([0.0, 0.0, -1.0])), [0.0, 0.0, 0.25])
    assert calls[-1] == ("set", {"right_j0": 0.0})
    arm.disconnect()
    assert not arm.is_connected


def test_stock_lerobot_calibrate_runs_on_the_hand(chain, tmp_path, monkeypatch) -> None:
    """`lerobot-calibrate \
        --robot.type=reboot_hand` path: connect(calibrate=False), calibrate(), disconnect()."""
    from lerobot.scripts.lerobot_calibrate import CalibrateConfig, calibrate

    run_calibration(monkeypatch, chain)
    calibrate(CalibrateConfig(robot=make_config(tmp_path, arm=FixedArmConfig())))
    saved = RebootHand(make_config(tmp_path, arm=FixedArmConfig())).calibration
    assert sorted(saved) == sorted(FINGER_JOINTS)
    assert saved["th_dip"].range_max == 2047 + round(RANGE_RAD[15][1] * K)
    assert all(m.table[TORQUE_ENABLE] == 0 for m in chain.motors.values())
