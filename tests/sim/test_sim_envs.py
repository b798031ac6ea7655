"""The RebootHand Gymnasium environments: ids, spaces, observation and info keys, termination, rewards."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import reboot_lerobot.sim  # noqa: F401  (registers the ids)
from reboot_lerobot.sim.scripted import ScriptedPush
from reboot_lerobot.sim.simulator import JOINT_LOWER, JOINT_UPPER, WRIST_LOWER, WRIST_UPPER

IN_HAND = ["RebootHand/ThreeProngPoseA-v0", "RebootHand/ThreeProngPoseB-v0", "RebootHand/TPipe-v0",
           "RebootHand/Football-v0"]


@pytest.mark.parametrize("env_id", IN_HAND)
def test_in_hand_spaces_keys_and_info(env_id):
    env = gym.make(env_id, image_size=64, include_object_state=True, max_episode_steps=3)
    try:
        obs, info = env.reset(seed=0)
        assert env.action_space.shape == (16,)
        assert np.allclose(env.action_space.low, JOINT_LOWER) and np.allclose(
            env.action_space.high, JOINT_UPPER
        )
        assert set(obs) == {"pixels", "agent_pos", "object_state"}
        assert set(obs["pixels"]) == {"overhead", "palm"}
        for img in obs["pixels"].values():
            assert img.shape == (64, 64, 3) and img.dtype == np.uint8
        assert obs["agent_pos"].shape == (19,) and obs["agent_pos"].dtype == np.float32
        assert obs["object_state"].shape == (13,)
        assert env.observation_space.contains(obs)
        assert {"success", "object_dropped", "goal_angle_deg"} <= set(info)
        steps, truncated = 0, False
        while not truncated:
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            steps += 1
            assert np.isfinite(reward) and not terminated
            assert reward <= 1.0 + 1e-6
        assert steps == 3
    finally:
        env.close()


def test_state_only_skips_rendering():
    env = gym.make("RebootHand/Football-v0", render_images=False)
    obs, _ = env.reset(seed=1)
    assert set(obs) == {"agent_pos"}
    env.step(env.action_space.sample())
    assert not env.unwrapped.sim._renderers
    env.close()


def test_reward_is_minus_goal_angle_plus_bonus():
    env = gym.make("RebootHand/ThreeProngPoseA-v0", render_images=False)
    env.reset(seed=2)
    sim = env.unwrapped.sim
    hold = sim.joint_positions().astype(np.float32)
    _, r, _, _, info = env.step(hold)
    expected = -np.radians(info["goal_angle_deg"]) + (1.0 if info["success"] else 0.0)
    assert r == pytest.approx(expected, abs=1e-6)
    env.close()


def test_dropped_object_terminates_with_penalty():
    env = gym.make("RebootHand/TPipe-v0", render_images=False)
    env.reset(seed=3)
    sim = env.unwrapped.sim
    sim.place_object(np.array([0.2, 0.2, 0.05]), np.array([1.0, 0.0, 0.0, 0.0]))  # knocked onto the table
    _, r, terminated, truncated, info = env.step(sim.joint_positions().astype(np.float32))
    assert info["object_dropped"] and terminated and not truncated and not info["success"]
    assert r < -9.0
    env.close()


def test_seeded_episodes_are_identical():
    def run(seed: int) -> np.ndarray:
        env = gym.make("RebootHand/ThreeProngPoseB-v0", image_size=32)
        env.action_space.seed(0)
        obs, _ = env.reset(seed=seed)
        for _ in range(4):
            obs, *_ = env.step(env.action_space.sample())
        env.close()
        return np.concatenate([obs["agent_pos"].ravel(), obs["pixels"]["palm"].ravel().astype(np.float32)])

    assert np.array_equal(run(5), run(5))
    assert not np.array_equal(run(5), run(6))


def test_in_hand_start_yaw_varies():
    env = gym.make("RebootHand/ThreeProngPoseA-v0", render_images=False)
    angles = {round(env.reset(seed=s)[1]["goal_angle_deg"], 1) for s in range(5)}
    assert len(angles) >= 4
    env.close()


@pytest.mark.parametrize("obj", ["three_prong", "t_pipe", "football"])
def test_reset_env(obj):
    env = gym.make("RebootHand/Reset-v0", object=obj, image_size=32, max_episode_steps=2)
    obs, info = env.reset(seed=0)
    assert env.action_space.shape == (19,)
    assert np.allclose(env.action_space.low[16:], WRIST_LOWER) and np.allclose(
        env.action_space.high[16:], WRIST_UPPER
    )
    assert set(obs["pixels"]) == {"overhead", "palm"} and obs["agent_pos"].shape == (19,)
    assert info["success"] is False and env.unwrapped.sim.object_on_table()
    _, r, terminated, truncated, info = env.step(env.action_space.sample())
    _, r, terminated, truncated, info = env.step(env.action_space.sample())
    assert truncated and r == 0.0
    env.close()


def test_reset_env_rejects_unknown_object():
    with pytest.raises(ValueError, match="object"):
        gym.make("RebootHand/Reset-v0", object="teapot")


def test_reposition_scripted_solve_returns_about_minus_twenty():
    env = gym.make("RebootHand/Reposition-v0", render_images=False)
    returns = []
    for seed in (1, 3):
        _, info = env.reset(seed=seed)
        start = info["distance_to_centre"]
        assert 0.08 <= start <= 0.14
        expert, ret = ScriptedPush(env.unwrapped.sim), 0.0
        truncated = False
        t = 0
        while not truncated:
            _, r, terminated, truncated, info = env.step(expert.action(t))
            ret += r
            t += 1
            assert not terminated
        assert info["distance_to_centre"] < 0.04
        returns.append(ret)
    assert t == 100
    assert all(-30.0 < r < -12.0 for r in returns), returns
    env.close()


def test_bad_action_is_refused():
    env = gym.make("RebootHand/Football-v0", render_images=False)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(19, np.float32))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(16, np.nan, np.float32))
    env.close()
