"""The scripted in-hand rotation expert: its gait search, its hold at the goal, and its prior recorded through
the real loop as a LeRobot replay dataset."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from reboot_lerobot.sim.scripted import RotationGait, ScriptedRotate, search_rotation_gait
from reboot_lerobot.sim.simulator import JOINT_LOWER, JOINT_UPPER


def test_gait_search_is_deterministic_and_stays_in_the_joint_ranges() -> None:
    a, stats = search_rotation_gait(seed=3, candidates=3, refine_rounds=1, steps=5)
    b, _ = search_rotation_gait(seed=3, candidates=3, refine_rounds=1, steps=5)
    assert json.dumps(a.to_json()) == json.dumps(b.to_json())
    assert RotationGait.from_json(json.loads(json.dumps(a.to_json()))).to_json() == a.to_json()
    assert a.period in (3, 4, 5, 6, 8) and stats["steps"] == 5 and stats["drops"] >= 0
    for t in range(12):
        q = a.targets(t)
        assert np.all(q >= JOINT_LOWER) and np.all(q <= JOINT_UPPER)


def test_expert_holds_the_centre_posture_at_the_goal_and_turns_elsewhere() -> None:
    gait = RotationGait(np.zeros(16), np.full(16, 0.2), np.zeros(16), 4)
    expert = ScriptedRotate(gait, "three_prong_pose_a")
    at_goal = np.array([1.0, 0.0, 0.0, 0.0])  # leg 0 points at the wall: Pose A
    turned = np.array([np.cos(np.radians(15)), 0.0, 0.0, np.sin(np.radians(15))])  # 30 deg of yaw off
    np.testing.assert_array_equal(expert.action(at_goal, t=1), gait.centre)
    np.testing.assert_allclose(expert.action(turned, t=1), gait.targets(1))
    assert not np.allclose(gait.targets(1), gait.centre)


def test_scripted_prior_is_a_replay_dataset_of_the_task_with_frozen_rewards(tmp_path: Path) -> None:
    from reboot_lerobot.data.meta import read_reboot_meta
    from reboot_lerobot.loop.scales import SimScale, sim_train_config
    from reboot_lerobot.loop.scripted_prior import record_scripted_in_hand_prior

    scale = SimScale(image_size=32, episode_steps=10, start_steps=10, eval_every=100, eval_episodes=1,
                     policy=replace(SimScale().policy, batch_size=8))
    cfg = sim_train_config(scale, "three_prong_pose_a", tmp_path / "prior", 0, 20)
    cfg.tensorboard = False
    gait = RotationGait(np.zeros(16), np.full(16, 0.2), np.zeros(16), 4)
    stats = record_scripted_in_hand_prior(cfg, gait, noise=0.1)
    assert stats["transitions"] == 20 and stats["episodes"] == 2
    assert json.loads((tmp_path / "prior" / "done.json").read_text())["transitions"] == 20
    meta = read_reboot_meta(tmp_path / "prior" / "replay")
    assert meta["task"] == "three_prong_pose_a"
    assert not (tmp_path / "prior" / "eval.csv").exists()  # no evaluation: the policy never acted


def test_lookahead_prior_records_the_controller_turning_the_object_toward_the_goal(tmp_path: Path) -> None:
    from reboot_lerobot.data.reader import read_columns
    from reboot_lerobot.loop.scales import SimScale
    from reboot_lerobot.loop.scripted_prior import lookahead_prior_replay
    from reboot_lerobot.tasks import goal_angles_deg

    scale = SimScale(image_size=32, episode_steps=15, start_steps=10, eval_every=100, eval_episodes=1,
                     policy=replace(SimScale().policy, batch_size=8))
    root = Path(lookahead_prior_replay(scale, "three_prong_pose_a", tmp_path / "expert", 30))
    assert json.loads((tmp_path / "expert" / "done.json").read_text())["episodes"] == 2
    assert not (tmp_path / "expert" / "eval.csv").exists()
    t = read_columns(root, ["index", "episode_index", "observation.environment_state"])
    state = np.stack(t["observation.environment_state"].to_numpy(zero_copy_only=False)).astype(np.float64)
    episodes = t["episode_index"].to_numpy()
    angles = goal_angles_deg("three_prong_pose_a", state[:, 3:7])
    for ep in np.unique(episodes):
        a = angles[episodes == ep]
        assert a[-1] < a[0] or a[0] <= 5.0, (ep, a[0], a[-1])  # greedy toward the goal (or already there)
    # rerunning finds the recording done and returns the same replay without recording again
    assert Path(lookahead_prior_replay(scale, "three_prong_pose_a", tmp_path / "expert", 30)) == root
