"""Nothing duplicated on resume: after a kill, the random streams continue from where the replay dataset says
the run is, never from the seed or from a checkpoint older than the data (episode contents compared, not
counts)."""

from __future__ import annotations

import dataclasses
import signal
from pathlib import Path

import numpy as np
import pytest
from test_kill_resume import SMALL, _kill
from test_reboot_loop import replay_table, small_cfg

from reboot_lerobot.data import schemas as S
from reboot_lerobot.loop.autonomous import train

# Every step a warm-up step (uniform random targets from the loop's stream), oracle resets (the simulator's
# stream): an episode is a pure function of the two streams, so a restarted stream records a bit-exact copy.
WARM = {**SMALL, "start_steps": 20, "eval_every": 1000, "freeze_at_end": False}


def _episodes(out: Path) -> list[dict[str, np.ndarray]]:
    table = replay_table(out / "replay")
    ep = table.column("episode_index").to_numpy()
    env = np.stack(table.column(S.ENV_STATE).to_numpy(zero_copy_only=False))
    act = np.stack(table.column(S.ACTION).to_numpy(zero_copy_only=False))
    return [{"first_object_state": env[ep == e][0], "actions": act[ep == e]} for e in np.unique(ep)]


@pytest.mark.parametrize(("kill_at", "every"), [("checkpoint.written:1", 1), ("writer.sealed:3", 2)],
                         ids=["before-the-first-checkpoint", "episodes-after-the-checkpoint"])
def test_resume_continues_the_random_streams_from_the_data(tmp_path: Path, kill_at: str, every: int) -> None:
    out = tmp_path / "run"
    cfg = small_cfg("three_prong_pose_a", out, **{**WARM, "checkpoint_every_episodes": every})
    assert _kill(cfg, kill_at) == -signal.SIGKILL
    train(dataclasses.replace(cfg, resume=True))
    eps = _episodes(out)
    assert len(eps) == 4
    for i in range(4):
        for j in range(i):  # no episode repeats another's start state or its actions
            assert not np.allclose(eps[i]["first_object_state"], eps[j]["first_object_state"]), (i, j)
            assert not np.allclose(eps[i]["actions"], eps[j]["actions"]), (i, j)


def test_a_run_without_a_kill_still_draws_what_it_always_drew(tmp_path: Path) -> None:
    """The streams are re-seeded only on resume: two uninterrupted runs of one seed record the same
    episodes."""
    a = _episodes_of(tmp_path / "a")
    b = _episodes_of(tmp_path / "b")
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x["first_object_state"], y["first_object_state"])
        np.testing.assert_array_equal(x["actions"], y["actions"])


def _episodes_of(out: Path) -> list[dict[str, np.ndarray]]:
    train(small_cfg("three_prong_pose_a", out, **{**WARM, "total_env_steps": 10}))
    return _episodes(out)
