"""SIGKILL at chosen moments (`reboot_lerobot.failpoints`), then resume: every complete episode once, counters
equal to the data, each evaluation once, a loadable checkpoint."""

from __future__ import annotations

import dataclasses
import multiprocessing
import signal
from pathlib import Path

import numpy as np
import pytest
from lerobot_policy_rlpd import RLPDConfig
from test_reboot_loop import replay_table, small_cfg

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.meta import read_reboot_meta
from reboot_lerobot.failpoints import run_with_kill_point
from reboot_lerobot.learner.metrics import read_eval_csv
from reboot_lerobot.loop.autonomous import RebootTrainer, train
from reboot_lerobot.loop.checkpoint import last_checkpoint, load_checkpoint
from reboot_lerobot.loop.config import LearnerConfig

# Tiny runs: 4 episodes of 5 steps, an evaluation at 10 and 20, a checkpoint after every episode.
SMALL = dict(total_env_steps=20, episode_steps=5, start_steps=5, eval_every=10, eval_episodes=1,
             checkpoint_every_episodes=1, torch_threads=1,
             learner=LearnerConfig(use_images=False, use_object_state=True),
             policy=RLPDConfig(push_to_hub=False, batch_size=8, utd_ratio=1))
# Killed runs are forked from a server that imported the package once (a fresh interpreter costs ~15 s here);
# it never rendered, so forking it is safe for MuJoCo.
_CTX = multiprocessing.get_context("forkserver")
_CTX.set_forkserver_preload(["reboot_lerobot.loop.autonomous"])

# (where the kill lands, what it interrupts)
POINTS = [
    ("writer.saved:1", "inside saving the first episode: nothing complete yet"),
    ("writer.saved:2", "inside saving episode 2 (LeRobot's save done, the seal not)"),
    ("writer.finalizing", "inside finalising the replay dataset at the end of the run"),
    ("checkpoint.written:2", "inside a checkpoint, before its folder is renamed"),
    ("checkpoint.renamed:3", "between the checkpoint folder's rename and the `last` link's"),
    ("checkpoint.renamed:5", "inside the end-of-run re-save of the step just checkpointed"),
    ("checkpoint.written:1", "before the first checkpoint exists"),
    ("eval.logged:1", "between an evaluation row and its checkpoint"),
    ("run.before_freeze", "at the end of the run, before the rewards are frozen"),
    ("freeze.file_rewritten:2", "inside freezing the rewards, two of four data files rewritten"),
]


def _kill(cfg, kill_at: str) -> int:
    proc = _CTX.Process(target=run_with_kill_point, args=(kill_at, train, cfg))
    proc.start()
    proc.join(300)
    if proc.is_alive():
        proc.kill()
    return proc.exitcode


def _check(out: Path) -> None:
    from lerobot_policy_rlpd import RLPDPolicy

    table = replay_table(out / "replay")
    episodes = table.column("episode_index").to_numpy()
    frames = table.column("frame_index").to_numpy()
    final = table.column(S.IS_FINAL_OBS).to_numpy()
    n_ep = len(np.unique(episodes))
    assert np.array_equal(np.unique(episodes), np.arange(n_ep))
    assert int((~final).sum()) == 20 and final.sum() == n_ep == 4  # every step once, every episode once
    for e in range(n_ep):
        f = frames[episodes == e]
        assert np.array_equal(f, np.arange(len(f))) and final[episodes == e][-1]
    ckpt = last_checkpoint(out)
    _, counters = load_checkpoint(ckpt)  # loadable, weights_only
    RLPDPolicy.from_pretrained(ckpt / "policy")
    assert counters["env_steps"] == 20 and counters["episodes"] == n_ep  # counters equal to the data
    assert [r["env_steps"] for r in read_eval_csv(out / "eval.csv")] == [10, 20]  # each evaluation once
    meta = read_reboot_meta(out / "replay")
    # the end-of-run freeze finished
    assert "reward_provenance" in meta and "reward_freeze_pending" not in meta
    assert set(table.column(S.REWARD_SOURCE).to_numpy()[~final]) == {int(S.RewardSource.VICE_FROZEN)}


@pytest.mark.parametrize(("kill_at", "moment"), POINTS, ids=[p for p, _ in POINTS])
def test_kill_then_resume_loses_and_repeats_nothing(tmp_path: Path, kill_at: str, moment: str) -> None:
    out = tmp_path / "run"
    cfg = small_cfg("three_prong_pose_a", out, **SMALL)
    assert _kill(cfg, kill_at) == -signal.SIGKILL, f"the run never reached {kill_at} ({moment})"
    with pytest.raises(FileExistsError, match="--resume=true"):  # the same command without --resume refuses
        RebootTrainer(cfg)
    train(dataclasses.replace(cfg, resume=True))  # ... and with it, resumes
    _check(out)


def test_resuming_with_another_task_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "run"
    cfg = small_cfg("three_prong_pose_a", out, **{**SMALL, "total_env_steps": 5, "freeze_at_end": False})
    train(cfg)
    other = small_cfg("three_prong_pose_b", out, **{**SMALL, "total_env_steps": 10}, resume=True)
    with pytest.raises(
        ValueError, match="task: recorded 'three_prong_pose_a', requested 'three_prong_pose_b'"
    ):
        RebootTrainer(other)
    # the earlier episodes keep their label
    assert read_reboot_meta(out / "replay")["task"] == "three_prong_pose_a"
