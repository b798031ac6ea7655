"""Relative in-hand control (`--learner.joint_step_rad`): the policy's action is each joint's offset from
where it is, capped at the step; the replay stores the offsets under their own names, and a prior of the other
kind of action is refused before training starts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from test_reboot_loop import small_cfg

from reboot_lerobot.data import schemas as S
from reboot_lerobot.hand.constants import JOINT_LOWER, JOINT_UPPER
from reboot_lerobot.loop.autonomous import RebootTrainer, train
from reboot_lerobot.loop.config import LearnerConfig, PriorSourceConfig
from reboot_lerobot.sim.horizon import angle_trace
from reboot_lerobot.sim.lookahead import LookaheadController, LookaheadParams
from reboot_lerobot.sim.simulator import HandSimulator

STEP = 0.2
RELATIVE = LearnerConfig(use_images=False, use_object_state=True, joint_step_rad=STEP)


def _table(root: Path):
    return pq.read_table(sorted((root / "data").rglob("*.parquet")))


def test_relative_run_acts_within_the_step_and_stores_the_offsets(tmp_path: Path) -> None:
    trainer = RebootTrainer(small_cfg("three_prong_pose_a", tmp_path / "rel", learner=RELATIVE))
    np.testing.assert_allclose(trainer.learner.policy.config.action_low, -STEP)
    np.testing.assert_allclose(trainer.learner.policy.config.action_high, STEP)
    trainer.run()
    table = _table(tmp_path / "rel" / "replay")
    final = table.column(S.IS_FINAL_OBS).to_numpy()
    actions = np.stack(table.column(S.ACTION).to_numpy(zero_copy_only=False))[~final]
    state = np.stack(table.column(S.STATE).to_numpy(zero_copy_only=False))[~final][:, :16]
    assert np.all(np.abs(actions) <= STEP + 1e-6) and np.abs(actions).max() > 0.5 * STEP  # warm-up spans it
    targets = state + actions  # what was sent: present position + offset, inside the joint limits
    assert np.all(targets >= JOINT_LOWER - 1e-5) and np.all(targets <= JOINT_UPPER + 1e-5)
    info = (tmp_path / "rel" / "replay" / "meta" / "info.json").read_text()
    assert S.RELATIVE_JOINT_KEYS[0] in info


def test_prior_of_the_other_kind_of_action_is_refused_with_the_fix(tmp_path: Path) -> None:
    train(small_cfg("three_prong_pose_a", tmp_path / "abs", total_env_steps=30, eval_every=30))
    prior = [PriorSourceConfig(root=str(tmp_path / "abs" / "replay"), reward="relabel")]
    with pytest.raises(ValueError, match="joint_step_rad") as err:
        RebootTrainer(small_cfg("three_prong_pose_b", tmp_path / "b", learner=RELATIVE, prior=prior))
    assert "absolute joint targets" in str(err.value) and "joint offsets" in str(err.value)


def test_relative_baselines_and_the_capped_lookahead_stay_within_the_step() -> None:
    sim = HandSimulator("three_prong", render=False, seed=0)
    try:
        _, held = angle_trace(sim, "three_prong_pose_a", "hold", 0, 20, joint_step=STEP)
        # holding the fingers still barely moves the valve
        assert np.isfinite(held).all() and np.ptp(held) < 5.0
        present = sim.joint_positions().copy()
        _, moved = angle_trace(sim, "three_prong_pose_a", "random", 0, 1, joint_step=STEP)
        assert np.isfinite(moved).all()
        ctrl = LookaheadController(sim, "three_prong_pose_a", LookaheadParams(max_step_rad=STEP), seed=0)
        present = sim.joint_positions().copy()
        cands = ctrl._candidates()
        assert (
            np.all(np.abs(cands - present) <= STEP + 1e-9) and cands.shape[0] == LookaheadParams().candidates
        )
    finally:
        sim.close()


def test_joint_step_must_be_a_positive_angle() -> None:
    for bad in (0.0, -0.1, float("nan"), 3.0):
        with pytest.raises(ValueError, match="learner.joint_step_rad"):
            LearnerConfig(joint_step_rad=bad)
