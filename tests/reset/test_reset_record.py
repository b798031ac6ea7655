"""Recording reset demos: the scripted expert through reboot-record, the SpaceMouse unplug path (the partial
episode is discarded), and stock `lerobot-record` driving the sim hand with the SpaceMouse plugin over fake
HID."""

from __future__ import annotations

import importlib.metadata

import numpy as np
import pytest
from fakes.fake_hid import FakeHid
from lerobot.datasets import LeRobotDataset

from reboot_lerobot.cli.record import DemoDatasetConfig, RecordResetConfig, run
from reboot_lerobot.data.schemas import reset_demo_features
from reboot_lerobot.data.writer import EpisodeWriter
from reboot_lerobot.reset.recorder import SpaceMouseSource, default_num_demos, record_demos
from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig
from reboot_lerobot.teleop import SpaceMouse, SpaceMouseConfig
from reboot_lerobot.teleop.hid_reports import encode_buttons, encode_translation
from reboot_lerobot.teleop.spacemouse import SpaceMouseDisconnectedError


def test_paper_counts():
    assert default_num_demos(True) == 160 and default_num_demos(False) == 30
    assert RecordResetConfig().num_episodes is None  # None -> the paper's count


def test_reboot_record_with_the_scripted_expert(tmp_path):
    root = tmp_path / "demos"
    cfg = RecordResetConfig(robot=RebootHandSimConfig(start="table", image_size=32, seed=1),
                            dataset=DemoDatasetConfig(root=root, include_env_state=True), num_episodes=2)
    stats = run(cfg)
    assert stats.saved == 2
    ds = LeRobotDataset("local/reboot_reset_demos", root=root, video_backend="pyav")
    assert ds.meta.total_episodes == 2 and ds.meta.total_frames == sum(stats.steps_saved)
    item = ds[len(ds) - 1]
    assert item["action"].shape == (19,) and item["observation.state"].shape == (19,)
    assert item["observation.images.overhead"].shape == (3, 32, 32)
    assert item["task"] == "three_prong"
    # the last frame holds the object lifted: its z is well above its resting height
    assert float(item["observation.environment_state"][2]) > 0.05


class _ScriptedMouse(SpaceMouseSource):
    """Plays a person: lift the cap for a few steps, click success; in episode 2 the cable is pulled."""

    def __init__(self, teleop, fake):
        super().__init__(teleop, require_ready_in_sim=False)
        self.fake, self.episode, self.t = fake, 0, 0

    def start_episode(self, robot, observation):
        super().start_episode(robot, observation)
        self.episode, self.t = self.episode + 1, 0

    def action(self, observation):
        self.t += 1
        self.fake.push(encode_translation(0, 0, -350))  # lift
        if self.episode == 1 and self.t == 4:
            self.fake.push(encode_buttons(2), encode_buttons(0))  # success click
        if self.episode == 2 and self.t == 3:
            self.fake.unplug()
        return super().action(observation)


def test_unplugged_mid_episode_discards_the_partial_episode(tmp_path):
    from reboot_lerobot.sim.reboot_hand_sim import RebootHandSim

    fake = FakeHid()
    robot = RebootHandSim(RebootHandSimConfig(start="table", image_size=16, seed=0))
    root = tmp_path / "demos"
    with fake.installed():
        teleop = SpaceMouse(SpaceMouseConfig())
        teleop.connect()
        robot.connect()
        writer = EpisodeWriter(
            root,
            "local/unplug",
            reset_demo_features(image_size=16),
            robot_type=robot.name,
            reboot_meta={"kind": "reset_demos"},
        )
        z0 = robot.get_observation()["wrist.z"]
        with pytest.raises(SpaceMouseDisconnectedError, match="mid-episode"):
            record_demos(robot, _ScriptedMouse(teleop, fake), writer, "three_prong", num_episodes=2,
                         prepare_episode=lambda r: r.reset("table"), progress=False)
        writer.close()
        robot.disconnect()
    ds = LeRobotDataset("local/unplug", root=root, video_backend="pyav")
    assert ds.meta.total_episodes == 1 and ds.meta.total_frames == 4  # only the complete, successful demo
    z = ds.hf_dataset["action"][-1][18]
    assert float(z) > z0  # the operator's lift reached the actions


def test_plugin_distribution_is_discoverable():
    from lerobot.teleoperators.config import TeleoperatorConfig
    from lerobot.utils.import_utils import register_third_party_plugins

    importlib.metadata.distribution("lerobot_teleoperator_reboot_spacemouse")
    register_third_party_plugins()
    assert TeleoperatorConfig.get_choice_class("reboot_spacemouse") is SpaceMouseConfig


def test_stock_lerobot_record_with_the_spacemouse(tmp_path):
    from lerobot.configs.dataset import DatasetRecordConfig
    from lerobot.scripts.lerobot_record import RecordConfig, record

    fake = FakeHid()
    fake.push(*[encode_translation(0, 0, -350)] * 3)  # the cap held lifted: the wrist rises
    cfg = RecordConfig(
        robot=RebootHandSimConfig(start="table", image_size=16, seed=0),
        teleop=SpaceMouseConfig(),
        dataset=DatasetRecordConfig(repo_id="local/stock_spacemouse", single_task="three_prong",
                                    root=tmp_path / "stock", fps=10, episode_time_s=1, reset_time_s=0,
                                    num_episodes=1, video=False, push_to_hub=False, no_stamp=True),
        play_sounds=False,
    )
    with fake.installed():
        ds = record(cfg)
    assert ds.meta.total_episodes == 1 and ds.meta.total_frames >= 5
    assert ds.meta.features["action"]["shape"] == (19,) or list(ds.meta.features["action"]["shape"]) == [19]
    actions = np.stack(LeRobotDataset("local/stock_spacemouse", root=tmp_path / "stock",
                                      video_backend="pyav").hf_dataset["action"])
    assert actions[-1, 18] > actions[0, 18] > 0.2  # the wrist z target keeps rising while the cap is held up
