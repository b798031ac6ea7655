"""The demo's positive control: real Pendulum-v1 runs (a prior run, then buffer init and scratch per seed) and
a sentence that says whether the speed-up is resolved."""

from __future__ import annotations

import json
from pathlib import Path

from reboot_lerobot.cli.demo import (
    DemoConfig,
    _positive_control,
    positive_control_in_words,
    positive_control_resolved,
)
from reboot_lerobot.learner.metrics import read_eval_csv
from reboot_lerobot.learner.policy_config import PendulumControlRLPDConfig
from reboot_lerobot.loop.gym_experiments import GymBufferInitScale


def test_a_speedup_whose_interval_excludes_one_is_called_resolved():
    words = positive_control_in_words({"value": 1.22, "lower_bound": False, "ci95": [1.11, 1.34]}, -400, 5)
    assert "1.22x sooner" in words and "1.11-1.34x" in words and "works" in words


def test_an_interval_that_includes_one_is_not_resolved_and_a_miss_says_the_path_is_broken():
    assert "not resolved" in positive_control_in_words(
        {"value": 1.05, "lower_bound": True, "ci95": [0.9, 1.2]}, -400, 3
    )
    slower = {"value": 0.8, "lower_bound": False, "bound": "exact", "ci95": [0.7, 0.9]}
    assert "suspect" in positive_control_in_words(slower, -400, 3) and not positive_control_resolved(slower)
    no_bound = {"value": 1.5, "lower_bound": False, "bound": "none", "ci95": [1.2, 1.8]}
    assert "no bound" in positive_control_in_words(no_bound, -400, 3) and not positive_control_resolved(
        no_bound
    )
    assert positive_control_resolved(
        {"value": 1.22, "lower_bound": False, "bound": "exact", "ci95": [1.11, 1.34]}
    )
    assert "broken" in positive_control_in_words({"value": None, "lower_bound": False}, -400, 3)


def test_positive_control_stage_trains_the_prior_first_and_loads_its_replay_frozen(tmp_path: Path):
    scale = GymBufferInitScale(steps=40, prior_steps=200,  # one whole 200-step episode
                               start_steps=20, eval_every=20, eval_episodes=1,
                               policy=PendulumControlRLPDConfig(batch_size=8, actor_hidden_dims=[16],
                                                                critic_hidden_dims=[16], num_critics=2))
    cfg = DemoConfig(output_dir=str(tmp_path / "demo"), control=scale, control_seeds=[0, 1],
                     control_threshold=-1e9)  # every run crosses at its first evaluation
    out = _positive_control(cfg)
    runs = tmp_path / "demo" / "positive_control" / "runs"
    for arm, seed in (("prior", 100), ("buffer_init", 0), ("buffer_init", 1), ("scratch", 0), ("scratch", 1)):
        assert (runs / arm / f"seed{seed}" / "done.json").exists(), (arm, seed)
    assert (runs / "prior" / "seed100" / "replay" / "meta" / "info.json").exists()
    assert not (runs / "scratch" / "seed0" / "replay").exists()  # only the prior keeps its replay
    # same seed, so the same start and the same evaluation before any update; after updates with the prior in
    # every batch the policies differ
    first, last = (
        [
            read_eval_csv(runs / arm / "seed0" / "eval.csv")[i]["eval_return"]
            for arm in ("buffer_init", "scratch")
        ]
        for i in (0, -1)
    )
    assert first[0] == first[1] and last[0] != last[1]
    assert out["steps_to_threshold_per_seed"] == {"buffer_init": {0: 20, 1: 20}, "scratch": {0: 20, 1: 20}}
    assert out["speedup"] == 1.0 and "includes 1" in out["in_words"] and out["resolved"] is False
    report = json.loads((tmp_path / "demo" / "positive_control" / "report" / "results.json").read_text())
    assert report["metric"] == "eval_return" and set(report["arms"]) == {"buffer_init", "scratch"}
