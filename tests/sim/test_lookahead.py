"""The solvability controller and the horizon traces: the controller leaves the simulator as it found it and
turns the object toward the goal; traces of the trivial policies read success at any horizon."""

from __future__ import annotations

import mujoco
import numpy as np

from reboot_lerobot.sim.horizon import angle_trace, success_at
from reboot_lerobot.sim.lookahead import LookaheadController, LookaheadParams
from reboot_lerobot.sim.simulator import JOINT_LOWER, JOINT_UPPER, HandSimulator
from reboot_lerobot.tasks import goal_angle_deg


def test_act_leaves_the_simulator_unchanged_and_stays_in_range() -> None:
    sim = HandSimulator("three_prong", render=False, seed=0)
    try:
        sim.reset_in_palm(np.random.default_rng(3))
        size = mujoco.mj_stateSize(sim.model, mujoco.mjtState.mjSTATE_INTEGRATION)
        before, after = np.empty(size), np.empty(size)
        mujoco.mj_getState(sim.model, sim.data, before, mujoco.mjtState.mjSTATE_INTEGRATION)
        q = LookaheadController(sim, "three_prong_pose_a", LookaheadParams(candidates=4), seed=0).act()
        mujoco.mj_getState(sim.model, sim.data, after, mujoco.mjtState.mjSTATE_INTEGRATION)
        np.testing.assert_array_equal(before, after)
        assert q.shape == (16,) and np.all(q >= JOINT_LOWER) and np.all(q <= JOINT_UPPER)
    finally:
        sim.close()


def test_the_controller_turns_the_valve_toward_the_goal() -> None:
    """From a start 25 degrees off Pose A, 40 steps of a small search bring it within 10 degrees (measured:
    the full controller reaches 5 degrees from every start of 6 in 150 steps,
    docs/results/skill_solvability)."""
    sim = HandSimulator("three_prong", render=False, seed=0)
    try:
        sim.reset_in_palm(np.random.default_rng(0), yaw=np.radians(25.0))
        start = goal_angle_deg("three_prong_pose_a", sim.object_pose()[1])
        ctrl = LookaheadController(
            sim, "three_prong_pose_a", LookaheadParams(candidates=8, lookahead=2), seed=0
        )
        for _ in range(40):
            sim.set_joint_targets(ctrl.act())
            sim.step()
        end = goal_angle_deg("three_prong_pose_a", sim.object_pose()[1])
        assert start > 15.0 and end < 10.0 and not sim.object_dropped(), (start, end)
    finally:
        sim.close()


def test_traces_give_success_at_every_horizon() -> None:
    sim = HandSimulator("three_prong", render=False, seed=0)
    try:
        start, hold = angle_trace(sim, "three_prong_pose_a", "hold", 0, 12)
        _, rand = angle_trace(sim, "three_prong_pose_a", "random", 0, 12)
    finally:
        sim.close()
    assert hold.shape == rand.shape == (12,) and np.all(np.isfinite(hold))
    assert abs(hold[-1] - start) < 5.0  # the cradle holds the valve where it lies
    angles = np.array([[9.0, 4.0, 6.0], [3.0, 2.0, np.inf]])  # episode 2 dropped at the last step
    assert success_at(angles, 1) == 0.5 and success_at(angles, 2) == 1.0 and success_at(angles, 3) == 0.0
