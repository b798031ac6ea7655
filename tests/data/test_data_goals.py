"""Goal collection on a robot without a simulator (the real-hand path): the person is prompted once per round,
the hand opens first, the wrist is held, and the procedure's numbers are checked."""

from __future__ import annotations

import numpy as np
import pytest

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.goals import GoalProcedure, collect_goals, goal_quat
from reboot_lerobot.data.writer import EpisodeWriter
from reboot_lerobot.hand.features import ACTION_KEYS, CAMERAS, STATE_KEYS


class StubHand:
    """The Robot methods collect_goals uses, with no simulator: what `reboot_hand` looks like to it."""

    name = "reboot_hand"

    def __init__(self):
        self.sent: list[dict] = []

    def get_observation(self) -> dict:
        obs = {k: 0.1 for k in STATE_KEYS} | {"wrist.z": 0.25}
        return obs | {c: np.full((16, 16, 3), len(self.sent) % 255, np.uint8) for c in CAMERAS}

    def send_action(self, action: dict) -> dict:
        self.sent.append(dict(action))
        return action


def test_real_hand_path_prompts_each_round(tmp_path):
    prompts: list[str] = []
    proc = GoalProcedure(num_frames=30, frames_per_round=5, close_s=0.2, random_s=0.3)
    robot = StubHand()
    with EpisodeWriter(tmp_path / "g", "local/g", S.goal_features(16), background=False,
                       reboot_meta={"kind": "goal_images", "task": "football"}) as w:
        n = collect_goals(robot, "football", w, proc, prompt=prompts.append, realtime=False)
    assert n == 30 and len(prompts) == 6 and "long axis" in prompts[0]
    # Each round: 5 opening steps (all joints 0), then 2 closing + 3 random steps; the wrist never moves.
    per_round = np.array([[a[k] for k in ACTION_KEYS] for a in robot.sent]).reshape(6, 10, 19)
    assert np.all(per_round[:, :5, :16] == 0.0)
    assert np.allclose(per_round[:, 5, :16], per_round[:, 6, :16])
    assert np.all(per_round[:, :, 18] == 0.25)
    from lerobot.datasets import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata("local/g", root=tmp_path / "g")
    assert (meta.total_episodes, meta.total_frames) == (6, 30)


def test_procedure_numbers_are_checked():
    assert GoalProcedure().num_rounds == 16  # 400 frames, 25 per round
    with pytest.raises(ValueError, match="frames_per_round=25"):
        GoalProcedure(frames_per_round=20)


@pytest.mark.parametrize("task", ["three_prong_pose_a", "three_prong_pose_b", "t_pipe", "football"])
def test_goal_orientation_meets_the_success_definition(task):
    from reboot_lerobot.tasks import is_success

    assert is_success(task, goal_quat(task), tol_deg=0.5)


def test_goal_angle_filter_is_sim_only_and_checked(tmp_path):
    with pytest.raises(ValueError, match="max_goal_angle_deg"):
        GoalProcedure(max_goal_angle_deg=0.0)
    proc = GoalProcedure(num_frames=5, frames_per_round=5, close_s=0.2, random_s=0.3, max_goal_angle_deg=5.0)
    with EpisodeWriter(tmp_path / "g", "local/g", S.goal_features(16), background=False,
                       reboot_meta={"kind": "goal_images", "task": "football"}) as w:
        with pytest.raises(ValueError, match="simulator's object pose"):
            collect_goals(StubHand(), "football", w, proc, prompt=lambda _: "", realtime=False)
        shifted = GoalProcedure(
            num_frames=5, frames_per_round=5, close_s=0.2, random_s=0.3, placement_shift_m=0.02
        )
        with pytest.raises(ValueError, match="placement_shift_m"):
            collect_goals(StubHand(), "football", w, shifted, prompt=lambda _: "", realtime=False)
    with pytest.raises(ValueError, match="placement_shift_m"):
        GoalProcedure(placement_shift_m=-0.01)


def test_goal_angle_filter_keeps_only_frames_in_the_goal_pose(tmp_path):
    """In the sim, the filter keeps frames within the angle and runs rounds until the set is full."""
    from reboot_lerobot.data.reader import read_columns
    from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig
    from reboot_lerobot.sim.reboot_hand_sim import RebootHandSim

    robot = RebootHandSim(RebootHandSimConfig(object="three_prong", image_size=32, seed=0))
    robot.connect()
    try:
        proc = GoalProcedure(num_frames=12, frames_per_round=5, close_s=0.2, random_s=0.3, random_scale=1.0,
                             max_goal_angle_deg=3.0)
        feats = S.goal_features(image_size=32, include_env_state=True)
        with EpisodeWriter(tmp_path / "g", "local/g", feats, background=False,
                           reboot_meta={"kind": "goal_images", "task": "three_prong_pose_a"}) as w:
            n = collect_goals(
                robot, "three_prong_pose_a", w, proc, rng=np.random.default_rng(0), realtime=False
            )
        # the placement shift puts the object down nearer the wrist, within the palm
        from reboot_lerobot.data.goals import place_in_goal_pose

        xs = {}
        for shift in (0.0, 0.03):
            rng = np.random.default_rng(1)
            place_in_goal_pose(robot, "three_prong_pose_a", rng=rng, shift_m=shift)
            xs[shift] = float(robot.simulator.object_pose()[0][0])
        with pytest.raises(ValueError, match="x_offset"):
            robot.simulator.reset_in_palm(np.random.default_rng(0), x_offset=float("nan"))
    finally:
        robot.disconnect()
    assert xs[0.03] < xs[0.0] - 0.003
    assert n == 12
    table = read_columns(tmp_path / "g", ["index", S.GOAL_ANGLE, "episode_index"])
    angles = np.asarray(table.column(S.GOAL_ANGLE).to_pylist(), np.float64).reshape(-1)
    assert len(angles) == 12 and angles.max() <= 3.0
