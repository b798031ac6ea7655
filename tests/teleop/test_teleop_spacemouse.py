"""SpaceMouse teleoperator against synthesized HID reports (byte level, through a fake `hid` module)."""

from __future__ import annotations

import numpy as np
import pytest
from fakes.fake_hid import FakeHid
from lerobot.teleoperators.utils import TeleopEvents, make_teleoperator_from_config

from reboot_lerobot.hand.features import ACTION_KEYS, JOINT_KEYS, WRIST_KEYS
from reboot_lerobot.teleop import SpaceMouse, SpaceMouseConfig
from reboot_lerobot.teleop.hid_reports import (
    SpaceMouseState,
    encode_buttons,
    encode_rotation,
    encode_translation,
    is_spacemouse,
    parse_report,
)
from reboot_lerobot.teleop.spacemouse import (
    STOP_RECORDING,
    SpaceMouseDisconnectedError,
    SpaceMouseNotFoundError,
)


def _cfg(**kw) -> SpaceMouseConfig:
    base = dict(initial_wrist=[0.0, 0.0, 0.3], wrist_lower=[-1, -1, 0], wrist_upper=[1, 1, 1],
                open_pose=[0.0] * 16, grasp_pose=[1.0] * 16)
    base.update(kw)
    return SpaceMouseConfig(**base)


@pytest.fixture
def mouse():
    fake = FakeHid()
    with fake.installed():
        sm = SpaceMouse(_cfg())
        sm.connect()
        yield sm, fake
        sm.disconnect()


def test_parse_reports_bytes():
    st = SpaceMouseState()
    # report 1: x=350, y=-1, z=256 (int16 little-endian)
    assert parse_report(bytes([1, 0x5E, 0x01, 0xFF, 0xFF, 0x00, 0x01]), st)
    assert (st.axes["x"], st.axes["y"], st.axes["z"]) == (350, -1, 256)
    assert parse_report(bytes([2, 0x10, 0x00, 0xF0, 0xFF, 0, 0]), st)
    assert (st.axes["rx"], st.axes["ry"], st.axes["rz"]) == (16, -16, 0)
    # combined 13-byte report of newer models carries rotation too
    assert parse_report(encode_translation(1, 2, 3, rotation=(4, 5, -6)), st)
    assert [st.axes[a] for a in ("x", "y", "z", "rx", "ry", "rz")] == [1, 2, 3, 4, 5, -6]
    assert parse_report(bytes([3, 0x02, 0x00]), st) and st.buttons == 2 and st.button(1) and not st.button(0)
    assert not parse_report(bytes([0x17, 100]), st)  # battery report: ignored
    assert encode_rotation(16, -16, 0) == bytes([2, 0x10, 0x00, 0xF0, 0xFF, 0, 0])
    assert encode_buttons(0x0102) == bytes([3, 0x02, 0x01])


def test_device_table():
    assert is_spacemouse({"vendor_id": 0x256F, "product_id": 0xC635})
    assert is_spacemouse({"vendor_id": 0x046D, "product_id": 0xC626})  # SpaceNavigator
    assert not is_spacemouse({"vendor_id": 0x046D, "product_id": 0xC52B})  # a Logitech mouse receiver


def test_registered_and_made_by_lerobot_factory():
    fake = FakeHid()
    with fake.installed():
        tel = make_teleoperator_from_config(_cfg())
        assert isinstance(tel, SpaceMouse)
        assert list(tel.action_features) == list(ACTION_KEYS)


def test_mapping_deadzone_scaling_and_clip(mouse):
    sm, fake = mouse
    a = sm.get_action()
    assert [a[k] for k in WRIST_KEYS] == [0.0, 0.0, 0.3]
    # below the dead zone (10% of 350): no motion
    fake.push(encode_translation(20, -20, 30))
    a = sm.get_action()
    assert [a[k] for k in WRIST_KEYS] == [0.0, 0.0, 0.3]
    # full deflection: cap away from the operator (-y), left (-x), lifted (-z) -> robot +x, +y, +z
    fake.push(encode_translation(0, 0, 0), encode_translation(-350, -350, -350))
    a = sm.get_action()
    np.testing.assert_allclose([a[k] for k in WRIST_KEYS], [0.01, 0.01, 0.31])
    # half deflection past the dead zone: (0.5 - 0.1) / 0.9 of the step; clipped beyond full scale
    fake.push(encode_translation(0, 0, 0), encode_translation(0, 700, 0))
    a = sm.get_action()  # the last report wins: y=+2x full scale clips to one step toward the robot (-x)
    np.testing.assert_allclose([a[k] for k in WRIST_KEYS], [0.0, 0.01, 0.31])
    fake.push(encode_translation(-175, 0, 0))
    a = sm.get_action()
    np.testing.assert_allclose([a[k] for k in WRIST_KEYS], [0.0, 0.01 + 0.01 * 0.4 / 0.9, 0.31])
    # feedback resyncs the reference to the robot's wrist; workspace clip applies
    sm.send_feedback({"wrist.x": 0.5, "wrist.y": 0.0, "wrist.z": 0.995})
    fake.push(encode_translation(0, 0, -350))
    a = sm.get_action()
    np.testing.assert_allclose([a[k] for k in WRIST_KEYS], [0.5, 0.0, 1.0])
    assert all(a[k] == 0.0 for k in JOINT_KEYS)


def test_grasp_toggle_and_events(mouse):
    sm, fake = mouse
    fake.push(encode_buttons(1), encode_buttons(0))  # click left: close
    assert all(sm.get_action()[k] == 1.0 for k in JOINT_KEYS)
    fake.push(encode_buttons(1), encode_buttons(0))  # click again: open
    assert all(sm.get_action()[k] == 0.0 for k in JOINT_KEYS)
    fake.push(encode_buttons(2), encode_buttons(0))  # right click: success
    ev = sm.get_teleop_events()
    assert ev[TeleopEvents.SUCCESS] and not ev[TeleopEvents.RERECORD_EPISODE] and not ev[STOP_RECORDING]
    assert not sm.get_teleop_events()[TeleopEvents.SUCCESS]  # latched once
    fake.push(encode_buttons(1), encode_buttons(3), encode_buttons(2), encode_buttons(0))  # chord
    ev = sm.get_teleop_events()
    assert (
        ev[TeleopEvents.RERECORD_EPISODE]
        and ev[TeleopEvents.TERMINATE_EPISODE]
        and not ev[TeleopEvents.SUCCESS]
    )
    assert not sm.fingers_closed  # a chord does not toggle the fingers
    fake.push(encode_buttons(2))
    sm.get_teleop_events()
    sm._press_t[1] -= 2.0  # held for 2 s
    fake.push(encode_buttons(0))
    ev = sm.get_teleop_events()
    assert ev[STOP_RECORDING] and ev[TeleopEvents.TERMINATE_EPISODE] and not ev[TeleopEvents.SUCCESS]
    fake.push(encode_translation(0, 0, -300))
    assert sm.get_teleop_events()[TeleopEvents.IS_INTERVENTION]


def test_dedicated_buttons():
    fake = FakeHid(product_id=0xC631)  # SpaceMouse Pro Wireless has more buttons
    with fake.installed():
        sm = SpaceMouse(_cfg(rerecord_button=4, stop_button=5))
        sm.connect()
        fake.push(encode_buttons(1 << 4), encode_buttons(0))
        assert sm.get_teleop_events()[TeleopEvents.RERECORD_EPISODE]
        fake.push(encode_buttons(1 << 5))
        assert sm.get_teleop_events()[STOP_RECORDING]


def test_absent_device_clear_error():
    fake = FakeHid(plugged=False)
    with fake.installed():
        sm = SpaceMouse(_cfg())
        with pytest.raises(SpaceMouseNotFoundError, match="plugged in"):
            sm.connect()


def test_unplugged_mid_episode(mouse):
    sm, fake = mouse
    fake.push(encode_translation(0, 0, -350))
    sm.get_action()
    fake.unplug()
    with pytest.raises(SpaceMouseDisconnectedError, match="mid-episode"):
        sm.get_action()
    assert not sm.is_connected


def test_bad_config_names_field():
    with pytest.raises(ValueError, match="axis_map"):
        SpaceMouseConfig(axis_map="-y,-q,-z")
    with pytest.raises(ValueError, match="grasp_pose"):
        SpaceMouseConfig(grasp_pose=[0.0] * 3)
