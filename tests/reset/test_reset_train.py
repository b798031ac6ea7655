"""Training a reset policy for a few steps through stock lerobot-train, then driving the sim hand with it."""

from __future__ import annotations

import json

import pytest

from reboot_lerobot.cli.record import DemoDatasetConfig, RecordResetConfig
from reboot_lerobot.cli.record import run as record
from reboot_lerobot.cli.train_reset import ResetDemosConfig, TrainResetConfig
from reboot_lerobot.cli.train_reset import run as train
from reboot_lerobot.hand.features import ACTION_KEYS
from reboot_lerobot.reset.mixture import ResetMixture, ResetRunner
from reboot_lerobot.reset.policy import load_reset_policy
from reboot_lerobot.reset.train import episodes_of
from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("reset") / "demos"
    record(RecordResetConfig(robot=RebootHandSimConfig(start="table", image_size=16, seed=3),
                             dataset=DemoDatasetConfig(root=root), num_episodes=2))
    return root


def test_episode_selection(demos):
    assert episodes_of(demos, "local/reboot_reset_demos", "three_prong") == [0, 1]
    with pytest.raises(ValueError, match="no episode of object 'football'"):
        episodes_of(demos, "local/reboot_reset_demos", "football")


def test_train_through_lerobot_train_and_run_on_the_sim(demos, tmp_path):
    out = tmp_path / "policies"
    summary = train(TrainResetConfig(dataset=ResetDemosConfig(root=demos), which="single", output_dir=out,
                                     steps=4, batch_size=4, torch_threads=1, num_workers=0))
    run = summary["runs"]["single_object_three_prong"]
    assert run["episodes"] == [0, 1] and run["last_loss"] is not None
    assert json.loads((out / "train_reset.json").read_text())["object"] == "three_prong"
    ckpt = out / "single_object_three_prong"
    assert (ckpt / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()

    from reboot_lerobot.sim.reboot_hand_sim import RebootHandSim

    policy = load_reset_policy(ckpt)
    robot = RebootHandSim(RebootHandSimConfig(start="table", image_size=16, seed=0))
    robot.connect()
    action = policy.act(robot.get_observation())
    assert list(action) == list(ACTION_KEYS)
    runner = ResetRunner(robot, ResetMixture(policy, policy, p_multi=0.8, seed=0),
                         is_ready=robot.simulator.ready_to_manipulate, max_steps=3, max_attempts=2,
                         before_attempt=lambda r: r.reset("table"))
    result = runner.run()
    assert result.attempts == (1 if result.success else 2) and runner.failures == (0 if result.success else 1)
    robot.disconnect()
    with pytest.raises(FileExistsError, match="overwrite"):
        train(TrainResetConfig(dataset=ResetDemosConfig(root=demos), which="single", output_dir=out, steps=1))
