"""Goal images, a trained VICE classifier and the robot's cameras that do not fit are refused as one line
naming the flag, the value and the fix, before the robot connects or a dataset is created."""

from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path

import pytest
from test_reboot_loop import small_cfg

from reboot_lerobot.errors import BadValueError
from reboot_lerobot.loop.config import LearnerConfig, RewardConfig
from reboot_lerobot.loop.preflight import check_vice_inputs
from reboot_lerobot.sim.reboot_hand_sim import RebootHandSimConfig

CAMS = ["overhead"]


@pytest.fixture(scope="module")
def goals(tmp_path_factory) -> Path:
    """A 32 px goal set from both cameras (3 frames: 1 closing step, 2 random)."""
    from reboot_lerobot.cli.collect_goals import CollectGoalsConfig, collect

    root = tmp_path_factory.mktemp("goals") / "g32"
    collect(
        CollectGoalsConfig(
            robot=RebootHandSimConfig(object="three_prong", image_size=32),
            task="three_prong_pose_a",
            root=str(root),
            num_frames=3,
            frames_per_round=3,
            close_s=0.1,
            random_s=0.2,
        )
    )
    return root


def _classifier(folder: Path, cameras: list[str], size: int) -> Path:
    from lerobot_policy_vice import ViceConfig, ViceRewardModel

    ViceRewardModel(ViceConfig(cameras=cameras, image_size=size, push_to_hub=False)).save_pretrained(folder)
    return folder


def _cfg(tmp_path: Path, goals: Path, size: int = 32, cameras: list[str] = CAMS, **reward):
    return small_cfg("three_prong_pose_a", tmp_path / "run",
                     robot=RebootHandSimConfig(object="three_prong", image_size=size),
                     reward=RewardConfig(type="vice", goal_root=str(goals), **reward),
                     learner=LearnerConfig(use_images=True, use_object_state=False, cameras=cameras))


def _refused(cfg) -> str:
    with pytest.raises(BadValueError) as err:
        check_vice_inputs(cfg)
    return str(err.value)


def test_goal_images_of_another_size_are_refused_in_one_line_before_anything_moves(
        goals: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    from reboot_lerobot.cli import train
    from reboot_lerobot.loop import autonomous

    def no_robot(_cfg):
        raise AssertionError("the robot connected")

    monkeypatch.setattr(autonomous, "make_robot_from_config", no_robot)
    out = tmp_path / "run"
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "reboot-train",
            f"--output_dir={out}",
            "--robot.type=reboot_hand_sim",
            "--robot.image_size=64",
            "--reward.type=vice",
            f"--reward.goal_root={goals}",
            "--learner.cameras=[overhead]",
            "--task=three_prong_pose_a",
        ],
    )
    with pytest.raises(SystemExit) as exit_info:
        train.main()
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_info.value.code == 2 and len(err) == 1, err
    assert f"--reward.goal_root={goals} holds 32x32 px goal images" in err[0], err
    assert "--robot.image_size=64" in err[0] and "reboot-collect-goals --robot.image_size=64" in err[0]
    assert not out.exists()  # no run folder, no replay dataset


def test_goal_set_without_the_cameras_vice_reads_is_refused(goals: Path, tmp_path: Path) -> None:
    overhead_only = tmp_path / "g"
    shutil.copytree(goals, overhead_only)
    info = overhead_only / "meta" / "info.json"
    meta = json.loads(info.read_text())
    del meta["features"]["observation.images.palm"]
    info.write_text(json.dumps(meta))
    msg = _refused(_cfg(tmp_path, overhead_only, cameras=["overhead", "palm"]))
    assert msg.startswith(f"--reward.goal_root={overhead_only} has no goal images from cameras ['palm']"), msg
    assert "--learner.cameras=['overhead']" in msg


def test_a_classifier_that_does_not_fit_the_goal_set_or_the_robot_is_refused(
    goals: Path, tmp_path: Path
) -> None:
    big = _classifier(tmp_path / "vice64", CAMS, 64)
    msg = _refused(_cfg(tmp_path, goals, vice_pretrained=str(big)))
    assert msg.startswith(
        f"--reward.vice_pretrained={big} was trained on 64 px images and --robot.image_size=32"
    )
    side = _classifier(tmp_path / "side", ["side"], 32)
    msg = _refused(_cfg(tmp_path, goals, vice_pretrained=str(side)))
    assert msg.startswith(
        f"--reward.vice_pretrained={side} reads cameras ['side'] the robot does not have"
    ), msg
    palm = _classifier(tmp_path / "palm" / "pretrained_model", ["palm"], 32)
    # fits: its camera, not the run's, counts
    check_vice_inputs(_cfg(tmp_path, goals, vice_pretrained=str(palm)))
    msg = _refused(_cfg(tmp_path, goals, vice_pretrained=str(palm.parent)))  # the run folder, not the model
    assert msg == f"--reward.vice_pretrained={palm.parent} holds no config.json; pass {palm}"


@pytest.mark.parametrize("value", ["{tmp}/no/such/vice", "./vice", "outputs/vice/pose_a/pretrained_model"])
def test_a_classifier_path_that_does_not_exist_is_refused_naming_the_flag(goals: Path, tmp_path: Path,
                                                                          value: str) -> None:
    value = value.format(tmp=tmp_path)
    msg = _refused(_cfg(tmp_path, goals, vice_pretrained=value))
    assert (
        msg.startswith(f"--reward.vice_pretrained={value} is not a folder here")
        and "reboot-train-vice" in msg
    )


def test_a_goal_root_that_does_not_exist_is_refused(tmp_path: Path) -> None:
    msg = _refused(_cfg(tmp_path, tmp_path / "nowhere"))
    assert msg.startswith(f"--reward.goal_root={tmp_path / 'nowhere'} is not a goal-image dataset"), msg


@pytest.mark.parametrize("flag", ["learner.fine_tune_from", "reset.multi_object_policy", "prior[0].root",
                                  "drop_reference"])
def test_every_local_path_of_a_run_that_does_not_exist_is_refused_naming_the_flag(
    tmp_path: Path, flag: str
) -> None:
    from reboot_lerobot.hand.config_reboot_hand import RebootHandConfig
    from reboot_lerobot.loop.config import PriorSourceConfig, ResetConfig, TransportConfig
    from reboot_lerobot.loop.preflight import check_before_start

    missing = str(tmp_path / "no" / "such" / "thing")
    kw = {"learner.fine_tune_from": dict(learner=LearnerConfig(use_images=False, use_object_state=True,
                                                               fine_tune_from=missing)),
          "reset.multi_object_policy": dict(reset=ResetConfig(mode="policy", multi_object_policy=missing)),
          "prior[0].root": dict(prior=[PriorSourceConfig(root=missing, reward="relabel")]),
          "drop_reference": dict(robot=RebootHandConfig(), drop_reference=missing,
                                 transport=TransportConfig(role="actor"))}[flag]
    with pytest.raises(BadValueError, match=rf"^--{re.escape(flag)}={re.escape(missing)} is not a"):
        check_before_start(small_cfg("three_prong_pose_a", tmp_path / "run", **kw))
