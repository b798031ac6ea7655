"""A VICE classifier trained on simulator goal images separates unseen goal frames from non-goal frames."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import torch
from lerobot_policy_vice import ViceConfig, ViceRewardModel

from reboot_lerobot.rewards import ViceTrainer
from reboot_lerobot.sim.simulator import HandSimulator
from reboot_lerobot.tasks import goal_angle_deg

TASK = "three_prong_pose_a"
KEY = "observation.images.overhead"
STEPS = 30


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _render_set(sim: HandSimulator, rng: np.random.Generator, n: int, goal: bool) -> dict[str, np.ndarray]:
    """Object resting in the palm (random palm position), yaw within 3 deg of a goal leg or >= 20 deg from
    all."""
    frames = []
    while len(frames) < n:
        sim.reset_in_palm(rng)
        pos, _ = sim.object_pose()
        if goal:
            yaw = math.radians(rng.choice([0.0, 120.0, 240.0]) + rng.uniform(-3.0, 3.0))
        else:
            yaw = rng.uniform(-math.pi, math.pi)
        sim.place_object(pos, _yaw_quat(yaw))
        angle = goal_angle_deg(TASK, sim.object_pose()[1])
        if (angle <= 5.0) != goal or (not goal and angle < 20.0):
            continue
        frames.append(sim.render("overhead").transpose(2, 0, 1))
    return {KEY: np.stack(frames)}


@pytest.mark.slow
def test_classifier_separates_unseen_sim_goal_frames():
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    sim = HandSimulator("three_prong", image_size=64, cameras=("overhead",), seed=0)
    try:
        t0 = time.perf_counter()
        train_goal, train_neg = _render_set(sim, rng, 64, True), _render_set(sim, rng, 64, False)
        test_goal, test_neg = _render_set(sim, rng, 32, True), _render_set(sim, rng, 32, False)
        t_render = time.perf_counter() - t0
    finally:
        sim.close()

    cfg = ViceConfig(cameras=["overhead"], image_size=64, device="cpu")
    trainer = ViceTrainer(ViceRewardModel(cfg), seed=0)
    before = trainer.evaluate(test_goal, test_neg)
    t0 = time.perf_counter()
    for _ in range(STEPS):
        gi, ni = rng.integers(0, 64, 32), rng.integers(0, 64, 32)
        info = trainer.update({KEY: train_goal[KEY][gi]}, {KEY: train_neg[KEY][ni]})
    t_train = time.perf_counter() - t0
    after = trainer.evaluate(test_goal, test_neg)
    print(
        f"\nVICE sim separation: ROC-AUC {before['roc_auc']:.3f} -> {after['roc_auc']:.3f}, accuracy "
        f"{after['accuracy']:.3f}, last loss {info['loss']:.3f}; render {t_render:.1f} s, {STEPS} updates "
        f"{t_train:.1f} s"
    )
    assert np.isfinite(info["loss"])
    assert after["roc_auc"] >= 0.85
    rewards = trainer.reward(test_goal)
    assert rewards.mean() > trainer.reward(test_neg).mean()
