"""A recording command run again on its dataset continues its seed sequence: the appended demos (and goal
rounds) are new draws, not the first run's again (episode contents compared, not counts)."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq

from reboot_lerobot.cli.collect_goals import CollectGoalsConfig, collect
from reboot_lerobot.cli.record import DemoDatasetConfig, RecordResetConfig, run
from reboot_lerobot.data import schemas as S
from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig


def _first_object_states(root) -> list[np.ndarray]:
    table = pq.read_table(sorted((root / "data").rglob("*.parquet")), columns=["episode_index", S.ENV_STATE])
    ep = table.column("episode_index").to_numpy()
    env = np.stack(table.column(S.ENV_STATE).to_numpy(zero_copy_only=False))
    return [env[ep == e][0] for e in np.unique(ep)]


def _all_different(states: list[np.ndarray]) -> None:
    for i in range(len(states)):
        for j in range(i):
            assert not np.allclose(states[i], states[j]), f"episode {i} starts where episode {j} did"


def test_the_same_reboot_record_twice_records_new_demos(tmp_path):
    root = tmp_path / "demos"
    cfg = RecordResetConfig(robot=RebootHandSimConfig(start="table", image_size=32),
                            dataset=DemoDatasetConfig(root=root, include_env_state=True), num_episodes=2)
    assert run(cfg).saved == 2
    assert run(cfg).saved == 2  # the same command, default seed 0
    starts = _first_object_states(root)
    assert len(starts) == 4
    _all_different(starts)


def test_the_same_reboot_collect_goals_twice_collects_new_rounds(tmp_path):
    cfg = CollectGoalsConfig(robot=RebootHandSimConfig(object="three_prong", image_size=32),
                             task="three_prong_pose_a", root=str(tmp_path / "goals"), num_frames=10,
                             frames_per_round=5, close_s=0.2, random_s=0.3)
    collect(cfg)
    collect(cfg)
    starts = _first_object_states(tmp_path / "goals")
    assert len(starts) == 4
    _all_different(starts)
