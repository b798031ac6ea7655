"""Stock LeRobot tools on this project's plugins (issue 28 item 3): `lerobot-train --policy.type=rlpd` refuses
at once in one line naming the commands to use; `lerobot-eval --env.type=reboot_hand` evaluates a saved RLPD
policy on a simulated in-hand task and writes its usual eval_info.json."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest
from lerobot_policy_rlpd.configuration_rlpd import LEROBOT_TRAIN_REFUSAL

from reboot_lerobot.cli.commands import COMMANDS
from reboot_lerobot.learner.gym_train import GymTrainConfig, make_policy


def test_lerobot_train_rlpd_refuses_before_loading_data(tmp_path: Path) -> None:
    missing = tmp_path / "no_dataset_here"  # had lerobot-train read data, this would fail differently
    code = "import sys; from lerobot.scripts.lerobot_train import main; sys.exit(main())"
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            code,
            "--policy.type=rlpd",
            "--policy.push_to_hub=false",
            "--steps=1",
            "--dataset.repo_id=local/none",
            f"--dataset.root={missing}",
            "--dataset.video_backend=pyav",
            f"--output_dir={tmp_path / 'out'}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 1, out.stderr[-2000:]
    lines = out.stderr.strip().splitlines()
    # (LeRobot itself may log torchcodec's load failure above it; no traceback of ours, no KeyError)
    assert lines[-1] == LEROBOT_TRAIN_REFUSAL, out.stderr[-2000:]
    assert "lerobot_policy_rlpd" not in out.stderr and "KeyError" not in out.stderr, out.stderr[-2000:]
    assert not (tmp_path / "out").exists() and not missing.exists()
    for command in ("reboot-train", "reboot-rl-gym"):  # names real console scripts
        assert command in COMMANDS and f"`{command} --" in lines[-1]


@pytest.mark.slow
def test_lerobot_eval_runs_a_saved_rlpd_policy_on_an_in_hand_task(tmp_path: Path, monkeypatch) -> None:
    import reboot_lerobot.sim  # noqa: F401  (the RebootHand ids)

    env = gym.make("RebootHand/ThreeProngPoseA-v0", image_size=64)
    policy = make_policy(env, GymTrainConfig(env="RebootHand/ThreeProngPoseA-v0"))
    env.close()
    policy.config.device = "cpu"
    policy.save_pretrained(tmp_path / "policy")
    assert (tmp_path / "policy" / "policy_preprocessor.json").is_file()

    from lerobot.scripts.lerobot_eval import main

    out = tmp_path / "eval"
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "lerobot-eval",
            f"--policy.path={tmp_path / 'policy'}",
            "--policy.device=cpu",
            "--env.type=reboot_hand",
            "--env.task=three_prong_pose_a",
            "--env.image_size=64",
            "--env.episode_length=3",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            f"--output_dir={out}",
        ],
    )
    main()
    info = json.loads((out / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1 and 0.0 <= info["overall"]["pc_success"] <= 100.0, info
    assert math.isfinite(info["overall"]["avg_sum_reward"]), info
    assert list((out / "videos").rglob("*.mp4")), "lerobot-eval rendered no video"
