"""The learner on a standard continuous-control task: `reboot-rl-gym` learns Gymnasium's Pendulum-v1 from
scratch (random policy about -1200; bound asserted: > -400 mean eval return after 2500 env steps, with a small
network and UTD 2 to keep it short), prints one JSON object per evaluation and writes the curve and the
policy; Dict(Box, image) spaces map to the dataset keys."""

from __future__ import annotations

import json
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy

from reboot_lerobot.cli import rl_gym
from reboot_lerobot.learner.obs import features_from_space, gym_obs_to_batch


@pytest.fixture
def restore_threads():
    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


def _policy(**kw) -> RLPDConfig:
    """A small RLPD config (16-unit hidden layers) for the gym trainer's tests."""
    return RLPDConfig(push_to_hub=False, actor_hidden_dims=[16, 16], critic_hidden_dims=[16, 16], **kw)


@pytest.mark.slow
def test_rl_gym_learns_pendulum(tmp_path, capsys, monkeypatch, restore_threads):
    out = tmp_path / "run"
    argv = ["reboot-rl-gym", "--env=Pendulum-v1", "--steps=2500", "--start_steps=300", "--eval_every=500",
            "--eval_episodes=3", "--policy.utd_ratio=2", "--policy.batch_size=128",
            "--policy.actor_hidden_dims=[64,64]", "--policy.critic_hidden_dims=[64,64]",
            "--torch_threads=1", "--progress=false", f"--output_dir={out}"]
    monkeypatch.setattr(sys, "argv", argv)
    rl_gym.main()
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.startswith("{")]
    assert [r["step"] for r in rows] == [500, 1000, 1500, 2000, 2500]
    first, last = rows[0]["eval_return_mean"], rows[-1]["eval_return_mean"]
    assert first < -700  # near-random early on
    assert last > -400 and last - first > 500, rows  # clearly learned
    assert (out / "learning_curve.csv").read_text().startswith("step,eval_return_mean")
    assert (out / "learning_curve.png").stat().st_size > 1000
    policy = RLPDPolicy.from_pretrained(out / "policy")
    assert policy.config.num_critics == 10 and policy.config.utd_ratio == 2


def test_dict_space_with_images_maps_to_dataset_keys():
    space = gym.spaces.Dict({
        "pixels": gym.spaces.Dict({"overhead": gym.spaces.Box(0, 255, (8, 8, 3), np.uint8),
                                   "palm": gym.spaces.Box(0, 255, (8, 8, 3), np.uint8)}),
        "agent_pos": gym.spaces.Box(-1, 1, (19,), np.float32),
        "object_state": gym.spaces.Box(-1, 1, (13,), np.float32),
    })
    feats = features_from_space(space)
    assert {k: tuple(f.shape) for k, f in feats.items()} == {
        "observation.images.overhead": (3, 8, 8), "observation.images.palm": (3, 8, 8),
        "observation.state": (19,), "observation.environment_state": (13,)}
    obs = space.sample()
    batch = gym_obs_to_batch(obs, space)
    assert batch["observation.images.palm"].shape == (1, 3, 8, 8)
    assert np.array_equal(batch["observation.images.palm"][0], obs["pixels"]["palm"].transpose(2, 0, 1))
    assert np.array_equal(batch["observation.state"][0], obs["agent_pos"])
    single = gym.spaces.Dict({"pixels": gym.spaces.Box(0, 255, (8, 8, 3), np.uint8),
                              "agent_pos": gym.spaces.Box(-1, 1, (2,), np.float32),
                              "extra": gym.spaces.Box(-1, 1, (3,), np.float32)})
    feats = features_from_space(single)
    assert tuple(feats["observation.state"].shape) == (5,) and "observation.images.pixels" in feats
    flat = gym_obs_to_batch(single.sample(), single)
    assert flat["observation.state"].shape == (1, 5)
    assert tuple(features_from_space(gym.spaces.Box(-1, 1, (3,)))["observation.state"].shape) == (3,)


class _PixelReach(gym.Env):
    """A tiny Dict(Box, image) task: the image shows the state; the reward is -|state - action|."""

    observation_space = gym.spaces.Dict({"pixels": gym.spaces.Box(0, 255, (32, 32, 3), np.uint8),
                                         "agent_pos": gym.spaces.Box(-1, 1, (2,), np.float32)})
    action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def _obs(self):
        img = np.zeros((32, 32, 3), np.uint8)
        img[..., 0] = int((self.s[0] + 1) * 127)
        return {"pixels": img, "agent_pos": self.s.astype(np.float32)}

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.s, self.t = self.np_random.uniform(-1, 1, 2), 0
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        reward = -float(np.abs(self.s - action).sum())
        self.s = self.np_random.uniform(-1, 1, 2)
        return self._obs(), reward, False, self.t >= 10, {}


def test_train_gym_on_a_pixel_env(tmp_path, restore_threads):
    from reboot_lerobot.learner.gym_train import GymTrainConfig, train_gym

    gym.register("RlpdTest/PixelReach-v0", entry_point=_PixelReach)
    rows = train_gym(GymTrainConfig(env="RlpdTest/PixelReach-v0", steps=30, start_steps=20, eval_every=15,
                                    eval_episodes=1, policy=_policy(batch_size=8, utd_ratio=1),
                                    output_dir=tmp_path, progress=False, torch_threads=1), log=lambda s: None)
    assert [r["step"] for r in rows] == [15, 30]
    policy = RLPDPolicy.from_pretrained(tmp_path / "policy")
    assert set(policy.config.image_keys) == {"observation.images.pixels"}
    assert policy.config.resolved_init_temperature == 0.1


def test_rl_gym_writes_a_replay_dataset_that_seeds_the_next_run(tmp_path, restore_threads):
    """Run A writes its episodes as a LeRobot replay dataset (a cut-off last episode is not stored); run B
    seeds its prior buffer from it and draws half of every batch from it."""
    from lerobot.datasets import LeRobotDataset

    from reboot_lerobot.learner import gym_train
    from reboot_lerobot.learner.gym_train import GymTrainConfig, train_gym
    from reboot_lerobot.learner.prior_config import PriorSourceConfig

    small = dict(env="Pendulum-v1", start_steps=100, eval_every=10_000, eval_episodes=1,
                 policy=_policy(batch_size=32, utd_ratio=1, num_critics=2), torch_threads=1, progress=False)
    a = GymTrainConfig(**small, steps=450, output_dir=tmp_path / "a", replay_root=tmp_path / "a" / "replay")
    train_gym(a, log=lambda _: None)
    ds = LeRobotDataset("local/rl_gym_pendulum_v1", root=tmp_path / "a" / "replay")
    assert ds.meta.total_episodes == 2 and ds.meta.total_frames == 2 * (200 + 1)  # + one final-obs row each
    assert ds.meta.features["observation.state"]["shape"] == (3,)

    seen: list[int] = []
    real_sample = gym_train.MixedSampler.sample

    def spy(self, n, generator=None, minibatches=1):
        batch = real_sample(self, n, generator, minibatches)
        seen.append(int(batch["is_prior"].sum()))
        return batch

    b = GymTrainConfig(**small, steps=150, output_dir=tmp_path / "b",
                       prior=[PriorSourceConfig(root=str(tmp_path / "a" / "replay"), reward="frozen")])
    import unittest.mock as mock

    with mock.patch.object(gym_train.MixedSampler, "sample", spy):
        train_gym(b, log=lambda _: None)
    assert seen == [16] * 50  # exactly half of every batch from run A's dataset
    with pytest.raises(ValueError, match="reward=frozen"):
        GymTrainConfig(prior=[PriorSourceConfig(root=str(tmp_path), reward="relabel")])


def test_rl_gym_piped_prints_parseable_lines_only(tmp_path):
    """Piped or logged, no progress bar (ours or the `datasets` "Map" bar of each saved episode) is glued to
    the JSON evaluation lines."""
    import json
    import os
    import subprocess
    import sys

    cmd = [
        sys.executable,
        "-m",
        "reboot_lerobot.cli.rl_gym",
        "--env=Pendulum-v1",
        "--steps=400",
        "--start_steps=300",
        "--eval_every=200",
        "--eval_episodes=1",
        "--policy.batch_size=16",
        "--policy.actor_hidden_dims=[16,16]",
        "--policy.critic_hidden_dims=[16,16]",
        "--policy.utd_ratio=1",
        f"--output_dir={tmp_path / 'out'}",
        f"--replay_root={tmp_path / 'replay'}",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    run = subprocess.run(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, timeout=600, check=True
    )
    assert "\r" not in run.stdout and "Map" not in run.stdout and "it/s" not in run.stdout
    evals = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    assert [e["step"] for e in evals] == [200, 400]
    assert not [
        line for line in run.stdout.splitlines() if '"eval_return_mean"' in line and not line.startswith("{")
    ]
