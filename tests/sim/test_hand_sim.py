"""The sim twin `reboot_hand_sim`, and discovery of both robots by stock LeRobot."""

from __future__ import annotations

import logging
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from lerobot.robots.utils import make_robot_from_config

from reboot_lerobot.hand import (
    FixedArmConfig,
    RebootHand,
    RebootHandConfig,
    UnsafeActionError,
)
from reboot_lerobot.hand.features import ACTION_KEYS, JOINT_KEYS, STATE_KEYS, WRIST_KEYS
from reboot_lerobot.sim import simulator as sim
from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig
from reboot_lerobot.sim.reboot_hand_sim import RebootHandSim


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    r = RebootHandSim(RebootHandSimConfig(id="sim0", image_size=64, seed=3,
                                          calibration_dir=tmp_path_factory.mktemp("cal")))
    r.connect()
    yield r
    r.disconnect()


def test_observation_keys_shapes_and_ground_truth(robot) -> None:
    obs = robot.get_observation()
    assert set(obs) == set(robot.observation_features)
    assert [k for k, v in robot.observation_features.items() if v is float] == list(STATE_KEYS)
    for cam in ("overhead", "palm"):
        assert obs[cam].shape == (64, 64, 3) and obs[cam].dtype == np.uint8 and obs[cam].std() > 1.0
    assert np.allclose([obs[k] for k in STATE_KEYS], robot.simulator.agent_pos(), atol=1e-6)
    assert np.allclose([obs[k] for k in WRIST_KEYS], sim.WRIST_READY, atol=0.02)
    assert robot.simulator.object_in_palm()  # start = palm
    # lerobot-record sizes its image writers from len(robot.cameras).
    assert sorted(robot.cameras) == ["overhead", "palm"]
    assert np.array_equal(robot.cameras["palm"].read(), obs["palm"])


def test_send_action_moves_the_sim(robot) -> None:
    q0 = np.array([robot.get_observation()[k] for k in JOINT_KEYS])
    target = np.clip(q0 + 0.3, sim.JOINT_LOWER, sim.JOINT_UPPER)
    wrist = sim.WRIST_READY + np.array([0.0, 0.0, 0.03])
    action = dict(zip(ACTION_KEYS, [*target, *wrist], strict=True))
    t0 = robot.simulator.data.time
    for _ in range(5):
        sent = robot.send_action(action)
    assert robot.simulator.data.time == pytest.approx(t0 + 5 * 0.1)  # one 10 Hz step per action
    assert sent == pytest.approx(action)
    obs = robot.get_observation()
    q = np.array([obs[k] for k in JOINT_KEYS])
    assert np.linalg.norm(q - target) < 0.5 * np.linalg.norm(q0 - target)
    assert obs["wrist.z"] == pytest.approx(wrist[2], abs=0.01)


def test_clipping_and_nan_refusal_match_the_real_hand(robot, caplog) -> None:
    action = {k: 0.0 for k in JOINT_KEYS}
    action["ff_pip.pos"] = 9.0
    with caplog.at_level(logging.WARNING, logger="reboot_lerobot.hand.safety"):
        sent = robot.send_action(action)
    assert sent["ff_pip.pos"] == pytest.approx(sim.JOINT_UPPER[2]) and set(robot.last_clipped) == {
        "ff_pip.pos"
    }
    assert sum(r.name == "reboot_lerobot.hand.safety" for r in caplog.records) == 1
    t0 = robot.simulator.data.time
    with pytest.raises(UnsafeActionError, match="non-finite"):
        robot.send_action({**action, "th_dip.pos": float("nan")})
    assert robot.simulator.data.time == t0  # refused: no step, no target change


def test_partial_action_keeps_the_other_targets(robot) -> None:
    robot.reset()
    before = np.array(robot.simulator.data.ctrl[:16])
    robot.send_action({"mf_mcp.pos": 0.5})
    after = np.array(robot.simulator.data.ctrl[:16])
    assert after[5] == pytest.approx(0.5) and np.delete(after, 5) == pytest.approx(np.delete(before, 5))


def test_table_start_and_config_errors(tmp_path) -> None:
    r = RebootHandSim(RebootHandSimConfig(object="t_pipe", image_size=32, start="table", seed=1,
                                          calibration_dir=tmp_path))
    r.connect()
    assert r.simulator.object_on_table() and r.simulator.object_name == "t_pipe"
    r.disconnect()
    with pytest.raises(ValueError, match="start must be one of"):
        RebootHandSimConfig(start="floor")
    bad = RebootHandSim(RebootHandSimConfig(object="cube", calibration_dir=tmp_path))
    with pytest.raises(ValueError, match="robot.object 'cube'"):
        bad.connect()


def test_real_and_sim_share_features_and_limits(tmp_path) -> None:
    real = RebootHand(RebootHandConfig(calibration_dir=tmp_path, arm=FixedArmConfig(), image_size=64))
    twin = RebootHandSim(RebootHandSimConfig(calibration_dir=tmp_path, image_size=64))
    assert real.observation_features == twin.observation_features
    assert real.action_features == twin.action_features
    lo, hi = real.joint_limits  # uncalibrated: the config defaults, which are the simulator's limits
    assert np.array_equal(lo, sim.JOINT_LOWER) and np.array_equal(hi, sim.JOINT_UPPER)
    assert np.array_equal(real.wrist_lower, sim.WRIST_LOWER) and np.array_equal(
        real.wrist_upper, sim.WRIST_UPPER
    )


def test_stock_lerobot_finds_both_robots(tmp_path) -> None:
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    assert "lerobot_robot_reboot_hand" in sys.modules
    assert isinstance(make_robot_from_config(RebootHandSimConfig(calibration_dir=tmp_path)), RebootHandSim)
    real = make_robot_from_config(RebootHandConfig(calibration_dir=tmp_path, arm=FixedArmConfig()))
    assert isinstance(real, RebootHand)


def test_lerobot_record_help_lists_the_robot_types() -> None:
    exe = Path(sys.executable).with_name("lerobot-record")
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    out = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    choices = re.search(r"--robot\.type \{([^}]*)\}", out.stdout)
    assert choices and {"reboot_hand", "reboot_hand_sim"} <= set(choices.group(1).split(","))
