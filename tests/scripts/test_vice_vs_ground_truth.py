"""scripts/vice_vs_ground_truth.py on a replay whose images track the goal angle: a VICE classifier trained on
the bright (near-goal) images ranks held-out frames by angle, and the report says so."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset

from reboot_lerobot.cli import train_vice
from reboot_lerobot.tasks import goal_angles_deg

REPO = Path(__file__).resolve().parents[2]
SIZE = 32
CAM = "observation.images.overhead"
TASK = "three_prong_pose_a"


def _yaw_quats(yaws: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(yaws / 2), np.zeros_like(yaws), np.zeros_like(yaws), np.sin(yaws / 2)], axis=1)


def _image(angle: float, rng) -> np.ndarray:
    base = 220 - 3 * angle  # brighter the closer to the goal
    return np.clip(base + rng.integers(-10, 10, (SIZE, SIZE, 3)), 0, 255).astype(np.uint8)


def _write(root: Path, repo_id: str, yaws: np.ndarray, episodes: int, with_state: bool) -> None:
    feats = {CAM: {"dtype": "image", "shape": (SIZE, SIZE, 3), "names": ["height", "width", "channels"]},
             "observation.state": {"dtype": "float32", "shape": (19,), "names": None}}
    if with_state:
        feats["observation.environment_state"] = {"dtype": "float32", "shape": (13,), "names": None}
    ds = LeRobotDataset.create(repo_id, fps=10, features=feats, root=root, use_videos=False)
    rng = np.random.default_rng(0)
    quats = _yaw_quats(yaws)
    angles = goal_angles_deg(TASK, quats)
    per = len(yaws) // episodes
    for e in range(episodes):
        for i in range(e * per, (e + 1) * per):
            frame = {CAM: _image(angles[i], rng), "task": TASK,
                     "observation.state": rng.uniform(-0.3, 0.3, 19).astype(np.float32)}
            if with_state:
                frame["observation.environment_state"] = np.concatenate(
                    [[0, 0, 0.1], quats[i], np.zeros(6)]
                ).astype(np.float32)
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()


def test_report_ranks_frames_by_goal_angle(tmp_path, monkeypatch):
    rng = np.random.default_rng(1)
    goal_yaws = np.array([y for y in rng.uniform(-math.pi, math.pi, 2000)
                          if goal_angles_deg(TASK, _yaw_quats(np.array([y])))[0] < 3])[:40]
    _write(tmp_path / "goals", "local/goals", goal_yaws, episodes=2, with_state=False)
    _write(
        tmp_path / "replay", "local/replay", rng.uniform(-math.pi, math.pi, 200), episodes=5, with_state=True
    )
    vice = tmp_path / "vice"
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "reboot-train-vice",
            f"--goal.root={tmp_path / 'goals'}",
            f"--negatives=[{{root: {tmp_path / 'replay'}}}]",
            f"--output_dir={vice}",
            "--steps=40",
            "--goals_per_batch=16",
            "--replay_per_batch=16",
            "--width_mult=0.25",
            "--holdout_fraction=0.4",
            "--exclude_successes=false",
        ],
    )
    train_vice.main()
    mod = _module()
    out = tmp_path / "report"
    assert mod.main(["--vice", str(vice), "--replay", str(tmp_path / "replay"), "--task", TASK,
                     "--output_dir", str(out), "--goals", str(tmp_path / "goals"),
                     "--goal_sets", str(tmp_path / "goals")]) == 0
    report = json.loads((out / "results.json").read_text())
    assert report["episodes"] == "held out by reboot-train-vice" and report["frames"] == 80
    assert (
        report["episode_indices"] == json.loads((vice / "eval.json").read_text())["heldout_negative_episodes"]
    )
    assert report["spearman_log_p_vs_minus_angle"] > 0.5
    assert "ROC-AUC" in (out / "results.md").read_text()
    assert (out / "reward_vs_angle.png").stat().st_size > 0
    # the images follow the angle, the joints are noise: the reward tracks the angle in every posture quartile
    posture = report["posture"]
    assert abs(posture["spearman_log_p_vs_minus_posture_distance"]) < 0.4
    assert all(
        q["frames"] == 20 and q["spearman_log_p_vs_minus_angle"] > 0.2 for q in posture["by_posture_quartile"]
    )
    (scored,) = report["goal_sets"]
    # the goals above 30-60 deg
    assert scored["frames"] == 40 and scored["mean_log_p"] > report["by_angle"][3]["mean_log_p"]


def _module():
    spec = importlib.util.spec_from_file_location("vvgt", REPO / "scripts" / "vice_vs_ground_truth.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_posture_distance_is_to_the_nearest_goal_frame():
    mod = _module()
    goals = np.zeros((3, 16))
    goals[1, 0], goals[2, 5] = 1.0, 2.0
    frames = np.zeros((2, 16))
    frames[0, 0] = 0.9  # 0.1 from goal 1
    frames[1, 5], frames[1, 6] = 2.0, 0.3  # 0.3 from goal 2
    np.testing.assert_allclose(mod.posture_distance(frames, goals, chunk=1), [0.1, 0.3], atol=1e-12)


# the constant reward below, on purpose
@pytest.mark.filterwarnings("ignore::scipy.stats.ConstantInputWarning")
def test_posture_analysis_of_a_reward_that_tracks_the_angle():
    mod = _module()
    rng = np.random.default_rng(0)
    dist, angle = rng.uniform(0.0, 2.0, 800), rng.uniform(0.0, 60.0, 800)
    out = mod.posture_analysis(-angle + rng.normal(0, 3, 800), angle, dist)
    assert abs(out["spearman_log_p_vs_minus_posture_distance"]) < 0.1
    assert all(q["spearman_log_p_vs_minus_angle"] > 0.9 for q in out["by_posture_quartile"])
    # undefined statistics are None, not NaN
    constant = mod.posture_analysis(np.zeros(8), angle[:8], dist[:8])
    assert constant["spearman_log_p_vs_minus_posture_distance"] is None
    json.dumps(constant, allow_nan=False)


def test_posture_analysis_separates_posture_from_angle():
    """A reward that follows posture only: rank correlation 1 with minus the distance, none with the angle
    within a posture quartile, and the mean reward falls quartile by quartile."""
    mod = _module()
    rng = np.random.default_rng(0)
    dist = rng.uniform(0.0, 2.0, 800)
    angle = rng.uniform(0.0, 60.0, 800)
    out = mod.posture_analysis(-dist, angle, dist)
    assert out["spearman_log_p_vs_minus_posture_distance"] == 1.0
    quartiles = out["by_posture_quartile"]
    assert [q["frames"] for q in quartiles] == [200] * 4
    means = [q["mean_log_p"] for q in quartiles]
    assert means == sorted(means, reverse=True)
    assert all(abs(q["spearman_log_p_vs_minus_angle"]) < 0.2 for q in quartiles)


def test_another_runs_replay_is_scored_whole(tmp_path):
    """Held-out episode numbers belong to the replay the classifier trained on; another replay is held out
    whole."""
    mod = _module()
    vice = tmp_path / "vice"
    vice.mkdir()
    assert mod.select_episodes(vice, tmp_path / "replay", "auto") == (None, "all")  # no eval.json
    with pytest.raises(FileNotFoundError, match="eval.json"):
        mod.select_episodes(vice, tmp_path / "replay", "heldout")
    (vice / "eval.json").write_text(
        json.dumps(
            {
                "heldout_negative_episodes": [3, 7],
                "config": {"negatives": [{"root": str(tmp_path / "replay")}]},
            }
        )
    )
    assert mod.select_episodes(vice, tmp_path / "replay", "auto") == ([3, 7], "held out by reboot-train-vice")
    assert mod.select_episodes(vice, tmp_path / "other", "auto") == (
        None, "all (a replay the classifier never trained on)")
    assert mod.select_episodes(vice, tmp_path / "other", "heldout")[0] == [3, 7]
    assert mod.select_episodes(vice, tmp_path / "replay", "all") == (None, "all")
    with pytest.raises(ValueError, match="episodes"):
        mod.select_episodes(vice, tmp_path / "replay", "some")
