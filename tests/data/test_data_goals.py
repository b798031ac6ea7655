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
