"""reboot-sim-rollout writes per-task GIFs, a contact sheet and a summary."""

from __future__ import annotations

import json

import imageio.v3 as iio
import pytest

from reboot_lerobot.cli.sim_rollout import SimRolloutConfig, rollout

TASKS = ["three_prong_pose_a", "three_prong_pose_b", "t_pipe", "football", "reset", "reposition"]


def test_rollout_writes_frames_and_summary(tmp_path):
    summary = rollout(SimRolloutConfig(output_dir=str(tmp_path), steps=4, image_size=32, sheet_frames=3))
    for task in TASKS:
        gif = iio.imread(tmp_path / f"{task}.gif")
        assert gif.ndim == 4 and gif.shape[1:3] == (32, 64)  # overhead | palm side by side
        assert {"steps", "success", "drops", "wall_s"} <= set(summary[task])
    sheet = iio.imread(tmp_path / "contact_sheet.png")
    assert sheet.shape[0] == 32 * len(TASKS)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["reset"]["pickup_steps"] > 0 and on_disk["t_pipe"]["steps"] == 4
    assert 1 <= len(on_disk["reset"]["attempts"]) <= 5


def test_bad_config_names_the_field():
    with pytest.raises(ValueError, match="steps"):
        SimRolloutConfig(steps=0)
    with pytest.raises(ValueError, match="image_size"):
        SimRolloutConfig(image_size=4)
