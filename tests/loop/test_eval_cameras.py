"""Evaluation renders only what it reads: a state policy's evaluation episodes render no camera on the
simulated hand (and score exactly what they score with both cameras rendered), training episodes still render
both for the replay, and a pixel policy's evaluation renders the cameras it sees."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from lerobot_policy_rlpd import RLPDConfig

from reboot_lerobot.hand.features import CAMERAS
from reboot_lerobot.loop.autonomous import RebootTrainer
from reboot_lerobot.loop.config import LearnerConfig, RebootTrainConfig, ResetConfig, RewardConfig
from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig


def _trainer(out: Path, use_images: bool) -> RebootTrainer:
    cfg = RebootTrainConfig(
        task="three_prong_pose_a",
        robot=RebootHandSimConfig(object="three_prong", image_size=32),
        output_dir=str(out),
        reward=RewardConfig(type="ground_truth"),
        reset=ResetConfig(mode="oracle"),
        learner=LearnerConfig(use_images=use_images, use_object_state=not use_images),
        policy=RLPDConfig(push_to_hub=False, batch_size=16),
        total_env_steps=30,
        episode_steps=15,
        start_steps=30,
        eval_every=1000,
        eval_episodes=1,
        tensorboard=False,
        freeze_at_end=False,
    )
    return RebootTrainer(cfg)


def _count_renders(trainer: RebootTrainer) -> list[str]:
    sim = trainer.robot.simulator
    calls: list[str] = []
    render = sim.render

    def counting(camera, *a, **kw):
        calls.append(camera)
        return render(camera, *a, **kw)

    sim.render = counting
    return calls


def test_state_policy_evaluation_renders_nothing_and_scores_the_same(tmp_path: Path) -> None:
    trainer = _trainer(tmp_path / "state", use_images=False)
    calls = _count_renders(trainer)
    lean = list(trainer.episodes.eval_episodes(2, env_steps=0))
    assert calls == []
    assert all(not any(k.startswith("observation.images") for k in f) for e in lean for f in e.frames)

    actor = trainer.episodes.actor
    actor.eval_cameras = lambda: CAMERAS  # the old behaviour: both cameras every step
    full = list(trainer.episodes.eval_episodes(2, env_steps=0))
    assert len(calls) == 2 * 2 * 16  # two cameras, two episodes, 15 steps + the first frame
    assert [e.final_angle_deg for e in lean] == [e.final_angle_deg for e in full]
    assert [np.stack(e.actions).tolist() for e in lean] == [np.stack(e.actions).tolist() for e in full]

    actor.eval_cameras = type(actor).eval_cameras.__get__(actor)
    assert trainer.robot.render_cameras == tuple(CAMERAS)  # restored after each evaluation episode
    calls.clear()
    trainer.run()  # training episodes are stored with both cameras
    assert sorted(set(calls)) == sorted(CAMERAS) and len(calls) >= 2 * 30


def test_pixel_policy_evaluation_renders_its_cameras(tmp_path: Path) -> None:
    trainer = _trainer(tmp_path / "pixels", use_images=True)
    calls = _count_renders(trainer)
    episode = next(trainer.episodes.eval_episodes(1, env_steps=0))
    assert sorted(set(calls)) == sorted(CAMERAS)
    assert all(f"observation.images.{c}" in episode.frames[-1] for c in CAMERAS)
