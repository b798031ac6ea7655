"""The autonomous REBOOT loop end to end in sim: one short run, buffer initialisation, resume after SIGKILL,
freeze."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from lerobot_policy_rlpd import RLPDConfig

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.meta import read_reboot_meta
from reboot_lerobot.learner.metrics import read_eval_csv
from reboot_lerobot.loop.autonomous import RebootTrainer, train
from reboot_lerobot.loop.checkpoint import last_checkpoint, load_checkpoint
from reboot_lerobot.loop.config import (
    LearnerConfig,
    PriorSourceConfig,
    RebootTrainConfig,
    ResetConfig,
    RewardConfig,
)
from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig

SMALL = dict(total_env_steps=60, episode_steps=15, start_steps=30, eval_every=30, eval_episodes=1,
             checkpoint_every_episodes=1, tensorboard=False)


def small_cfg(task: str, out: Path, **kw) -> RebootTrainConfig:
    base = dict(
        task=task,
        robot=RebootHandSimConfig(object="three_prong", image_size=32),
        output_dir=str(out),
        reward=RewardConfig(type="ground_truth"),
        reset=ResetConfig(mode="oracle"),
        learner=LearnerConfig(use_images=False, use_object_state=True),
        policy=RLPDConfig(push_to_hub=False, batch_size=16),
        **SMALL,
    )
    base.update(kw)
    return RebootTrainConfig(**base)


def replay_table(root: Path):
    return pq.read_table(sorted((root / "data").rglob("*.parquet")))


@pytest.mark.parametrize("in_background", [True, False])
def test_loop_records_learns_evaluates_and_freezes(tmp_path: Path, in_background: bool) -> None:
    """The dataset is complete and consistent whether a background thread or the loop itself saves the
    episodes."""
    trainer = RebootTrainer(
        small_cfg("three_prong_pose_a", tmp_path / "a", write_in_background=in_background)
    )
    assert (trainer.replay.writer._thread is not None) == in_background
    rows = trainer.run()
    assert [r["env_steps"] for r in rows] == [30, 60]
    assert all(0.0 <= r["success_rate"] <= 1.0 for r in rows)
    assert all(0.0 <= r["final_angle_deg"] <= 90.0 for r in rows)  # 3-prong: at most 60 deg from a goal leg
    root = tmp_path / "a" / "replay"
    table = replay_table(root)
    episodes = table.column("episode_index").to_numpy()
    final = table.column(S.IS_FINAL_OBS).to_numpy()
    assert len(np.unique(episodes)) == 4 and final.sum() == 4  # one final-observation row per episode
    assert int((~final).sum()) == 60  # every environment step is a replay transition
    prov = read_reboot_meta(root)["reward_provenance"]
    assert prov["checkpoint_id"] == "sim-ground-truth/three_prong_pose_a" and len(prov["sha256"]) == 64
    src = table.column(S.REWARD_SOURCE).to_numpy()
    assert set(src[~final]) == {int(S.RewardSource.VICE_FROZEN)}
    ckpt = last_checkpoint(tmp_path / "a")
    assert (ckpt / "policy" / "config.json").exists() and (tmp_path / "a" / "learning_curve.png").exists()
    _, counters = load_checkpoint(ckpt)
    assert counters["env_steps"] == 60 and counters["episodes"] == 4 and counters["updates"] > 0


def test_buffer_initialisation_mixes_prior_and_online(tmp_path: Path) -> None:
    train(small_cfg("three_prong_pose_a", tmp_path / "a"))
    cfg = small_cfg("three_prong_pose_b", tmp_path / "b",
                    prior=[PriorSourceConfig(root=str(tmp_path / "a" / "replay"), reward="relabel")])
    trainer = RebootTrainer(cfg)
    assert len(trainer.prior) == 60 and bool(trainer.prior.relabel.all())
    trainer.run()
    batch = trainer.sampler.sample(32, np.random.default_rng(0), minibatches=4)
    prior_rows = batch["is_prior"]
    assert int(prior_rows.sum()) == 16 and prior_rows.reshape(4, 8).sum(1).tolist() == [4] * 4  # half of each
    # Same-object prior rows get the current task's (Pose B) reward, not the frozen Pose A one.
    relabelled = trainer.learner.prepare(batch)["rewards"][prior_rows].numpy()
    nxt = {k: v[prior_rows].numpy() for k, v in batch["next_observations"].items()}
    np.testing.assert_allclose(relabelled, trainer.reward(nxt), rtol=1e-6)


def test_refuses_to_overwrite_a_run_without_resume(tmp_path: Path) -> None:
    train(small_cfg("three_prong_pose_a", tmp_path / "a", total_env_steps=30, eval_every=30))
    with pytest.raises(FileExistsError, match="--resume=true"):
        RebootTrainer(small_cfg("three_prong_pose_a", tmp_path / "a"))


def test_scripted_reset_then_in_hand_episode(tmp_path: Path) -> None:
    """The reset runner picks the object up from the table, hands it over palm up, then the in-hand episode
    runs."""
    cfg = small_cfg("three_prong_pose_a", tmp_path / "s", reset=ResetConfig(mode="scripted", max_attempts=3),
                    total_env_steps=15, eval_every=1000, freeze_at_end=False)
    trainer = RebootTrainer(cfg)
    trainer.run()
    assert trainer.counters["episodes"] == 1
    assert trainer.counters["reset_attempts"] >= 1


RESUME_ARGS = ["--task=three_prong_pose_a", "--robot.type=reboot_hand_sim", "--robot.image_size=32",
               "--reward.type=ground_truth", "--reset.mode=oracle", "--learner.use_images=false",
               "--learner.use_object_state=true", "--policy.batch_size=16", "--total_env_steps=150",
               "--episode_steps=15", "--start_steps=30", "--eval_every=45", "--eval_episodes=1",
               "--checkpoint_every_episodes=3", "--tensorboard=false"]


def _episodes_on_disk(root: Path) -> int:
    """Episodes LeRobot's info.json counts; 0 while it is missing or being rewritten (read mid-write, not
    atomic)."""
    try:
        return json.loads((root / "replay" / "meta" / "info.json").read_text())["total_episodes"]
    except (FileNotFoundError, json.JSONDecodeError, KeyError):
        return 0


def test_resume_after_sigkill_loses_and_duplicates_nothing(tmp_path: Path) -> None:
    out = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "reboot_lerobot.cli.train", f"--output_dir={out}", *RESUME_ARGS],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.time() + 240
        # Kill once a checkpoint exists and at least one more episode has been flushed after it.
        while time.time() < deadline:
            ckpt = last_checkpoint(out)
            if ckpt is not None and _episodes_on_disk(out) > load_checkpoint(ckpt)[1]["episodes"]:
                break
            assert proc.poll() is None, "the training process ended before it could be killed"
            time.sleep(0.2)
        else:
            pytest.fail("no checkpoint followed by a new episode within 240 s")
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    killed_at = load_checkpoint(last_checkpoint(out))[1]["episodes"]

    from reboot_lerobot.cli.train import main  # same command plus --resume=true

    sys_argv = sys.argv
    sys.argv = ["reboot-train", f"--output_dir={out}", *RESUME_ARGS, "--resume=true"]
    try:
        main()
    finally:
        sys.argv = sys_argv

    table = replay_table(out / "replay")
    episodes = table.column("episode_index").to_numpy()
    frames = table.column("frame_index").to_numpy()
    final = table.column(S.IS_FINAL_OBS).to_numpy()
    n_ep = len(np.unique(episodes))
    assert np.array_equal(np.unique(episodes), np.arange(n_ep))  # contiguous, nothing lost
    assert int((~final).sum()) == 150 and final.sum() == n_ep  # each step once, no duplicate episode
    for e in range(n_ep):  # every episode intact: frames 0..T in order, one final row at the end
        f = frames[episodes == e]
        assert np.array_equal(f, np.arange(len(f))) and final[episodes == e][-1]
    _, counters = load_checkpoint(last_checkpoint(out))
    assert counters["env_steps"] == 150 and counters["episodes"] == n_ep > killed_at
    steps = [r["env_steps"] for r in read_eval_csv(out / "eval.csv")]
    assert steps == sorted(set(steps))  # no evaluation logged twice


def test_loop_with_vice_rewards_from_pixels(tmp_path: Path) -> None:
    """The paper's setting, tiny: cameras in, VICE trained once per episode on goals vs online replay, its
    log-probabilities relabel the online rows, and the final classifier freezes the replay rewards."""
    from reboot_lerobot.cli.collect_goals import CollectGoalsConfig, collect

    goals = tmp_path / "goals"
    collect(CollectGoalsConfig(robot=RebootHandSimConfig(object="three_prong", image_size=32),
                               task="three_prong_pose_a", root=str(goals), num_frames=25))
    cfg = small_cfg("three_prong_pose_a", tmp_path / "v", total_env_steps=30, eval_every=30,
                    reward=RewardConfig(type="vice", goal_root=str(goals), vice_batch_size=8),
                    learner=LearnerConfig(use_images=True, use_object_state=False, cameras=["overhead"]),
                    policy=RLPDConfig(push_to_hub=False, batch_size=8))
    trainer = RebootTrainer(cfg)
    assert trainer.reward.relabel_online and "observation.images.overhead" in trainer.buffer_keys
    trainer.run()
    assert trainer.reward.trainer.num_updates == 2  # one VICE step per episode
    root = tmp_path / "v" / "replay"
    prov = read_reboot_meta(root)["reward_provenance"]
    assert prov["checkpoint_id"].endswith("vice") and len(prov["sha256"]) == 64
    rewards = replay_table(root).column(S.REWARD).to_numpy()
    final = replay_table(root).column(S.IS_FINAL_OBS).to_numpy()
    assert np.all(rewards[~final] <= 0.0)  # log p(goal | o) is never positive
