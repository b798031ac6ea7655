"""The report statistics on inputs with answers worked out by hand: first vs sustained crossing, censoring
at the run's last evaluation, the paired bootstrap, the exact sign-flip test, the resolution rule and the
prior's steps."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from reboot_lerobot.loop.report import write_report
from reboot_lerobot.loop.statistics import (
    comparison,
    counted_steps,
    first_crossing,
    paired_bootstrap_mean,
    paired_bootstrap_ratio,
    resolution,
    sign_flip_p,
    smallest_p,
    speedup,
    sustained_crossing,
    threshold_table,
)


def rows(seed: int, values: list[float], metric: str = "success_rate",
         every: int = 100) -> list[dict[str, float]]:
    return [{"env_steps": float(every * (i + 1)), "wall_s": float(i + 1), metric: v, "seed": float(seed)}
            for i, v in enumerate(values)]


def test_first_and_sustained_crossing_higher_and_lower_is_better() -> None:
    up = rows(0, [0.0, 0.4, 0.2, 0.5, 0.6])  # crosses at 200, falls back at 300, stays from 400
    assert first_crossing(up, 0.3) == 200 and sustained_crossing(up, 0.3) == 400
    down = rows(0, [30.0, 24.0, 27.0, 25.0, 20.0], "final_angle_deg")  # <= 25 at 200, back above, from 400 on
    assert first_crossing(down, 25.0, "final_angle_deg") == 200
    assert sustained_crossing(down, 25.0, "final_angle_deg") == 400
    ends_below = rows(0, [0.4, 0.5, 0.2])  # the last evaluation is not past it: never sustained
    assert first_crossing(ends_below, 0.3) == 100 and sustained_crossing(ends_below, 0.3) is None
    nan = rows(0, [0.4, math.nan, 0.4])  # a NaN evaluation does not reach
    assert sustained_crossing(nan, 0.3) == 300
    # crossed at once and stayed: the same as first
    assert sustained_crossing(rows(0, [0.4, 0.4]), 0.3) == 100


def test_the_table_holds_both_crossings_and_censored_seeds_count_at_their_last_evaluation() -> None:
    results = {"ours": rows(0, [0.4, 0.1, 0.5]) + rows(1, [0.1, 0.2, 0.4]),
               "base": rows(0, [0.0, 0.1, 0.2]) + rows(1, [0.1, 0.4])}  # base s1 stops at 200
    t = threshold_table(results, 0.3)
    assert t["ours"]["steps_to_threshold"] == {0: 100.0, 1: 300.0}
    assert t["ours"]["sustained"]["steps_to_threshold"] == {0: 300.0, 1: 300.0}
    assert t["ours"]["sustained"]["mean"] == 300.0 and t["ours"]["sustained"]["reached"] == "2/2"
    assert t["base"]["steps_to_threshold"] == {0: None, 1: 200.0} and t["base"]["reached"] == "1/2"
    # never crossed: counted at the budget it ran (300 for s0) and flagged censored
    assert counted_steps(t["base"], "first", budget=300) == {0: (300.0, True), 1: (200.0, False)}
    with_prior = counted_steps(t["base"], "first", budget=300, prior=1000)
    assert with_prior == {0: (1300.0, True), 1: (1200.0, False)}


def test_paired_bootstrap_identical_arms_and_a_constant_speedup() -> None:
    steps = [9000.0, 10000.0, 9032.0, 10000.0]
    same = paired_bootstrap_ratio(steps, steps)
    assert same[0] <= 1.0 <= same[1]
    assert paired_bootstrap_ratio([2 * s for s in steps], steps) == [2.0, 2.0]  # every resample is exactly 2
    assert paired_bootstrap_ratio([17.3, 5.1, 8.9], [1.3 * 17.3 / 2.6, 5.1 / 2, 8.9 / 2]) is not None
    assert paired_bootstrap_ratio([1.0], [2.0]) is None  # one seed: no interval
    with pytest.raises(ValueError, match="one value per seed"):
        paired_bootstrap_ratio([1.0, 2.0], [1.0])


def test_paired_bootstrap_on_two_seeds_by_hand() -> None:
    """Baseline [2, 4] steps, ours [1, 1]: the four joint resamples (0,0), (0,1), (1,0), (1,1) give ratios
    2, 3, 3, 4; numpy's linear percentiles of [2, 3, 3, 4] at 2.5 and 97.5 are 2 + 0.075 and 3 + 0.925.
    Resampling the arms separately would mix seeds; jointly, seed i's baseline always goes with seed i's
    ours."""
    lo, hi = paired_bootstrap_ratio([2.0, 4.0], [1.0, 1.0])
    assert lo == pytest.approx(2.075) and hi == pytest.approx(3.925)
    lo, hi = paired_bootstrap_mean([1.0, 3.0])  # means 1, 2, 2, 3
    assert lo == pytest.approx(1.075) and hi == pytest.approx(2.925)


def test_sign_flip_p_by_hand() -> None:
    # d = [1, 2, 3]: the 8 sign patterns give |sums| 6, 0, 2, 4, 4, 2, 0, 6; two reach the observed 6
    assert sign_flip_p([1.0, 2.0, 3.0]) == 2 / 8 == smallest_p(3)
    # d = [1, 2, 3, -1]: observed |5|; |sum| >= 5 when the flipped |d| sum to at most 1 ({}, either 1) or
    # their mirror: 6 of 16
    assert sign_flip_p([1.0, 2.0, 3.0, -1.0]) == 6 / 16
    assert sign_flip_p([1.0, -1.0]) == 1.0  # observed 0: every pattern is as extreme
    assert sign_flip_p([5.0, 1.0, 2.0, 3.0, 4.0, 6.0]) == 2 / 64  # 6 seeds, all the same sign: the smallest p
    assert sign_flip_p([1.0]) is None
    assert smallest_p(4) == 0.125  # 4 seeds can never give p < 0.05


def test_resolution_says_which_and_a_censored_run_that_could_reverse_it_blocks_it() -> None:
    by_ci = resolution([1.8, 3.0], 0.125, 1.0, "1.80-3.00x")
    assert by_ci["resolved"] and by_ci["resolved_by"] == "interval" and "p = 0.125" in by_ci["why"]
    by_p = resolution([0.9, 3.0], 0.03125, 1.0, "0.90-3.00x")
    assert by_p["resolved"] and by_p["resolved_by"] == "test"
    both = resolution([1.1, 3.0], 0.03125, 1.0, "1.10-3.00x")
    assert both["resolved_by"] == "interval and test"
    neither = resolution([0.9, 3.0], 0.25, 1.0, "0.90-3.00x")
    assert not neither["resolved"] and neither["why"].startswith(
        "not resolved: the paired interval 0.90-3.00x includes 1 and the paired test gives p = 0.25")
    blocked = resolution([1.8, 3.0], 0.125, 1.0, "1.80-3.00x", unsafe="ours missed")
    assert not blocked["resolved"] and blocked["censored_could_reverse"]
    assert blocked["why"].endswith("ours missed")
    assert not resolution(None, None, 1.0, "-")["resolved"]


def test_speedup_first_vs_sustained_with_and_without_the_prior() -> None:
    """ours crosses at 100 (s0, falls back, stays from 300) and 200 (s1); base at 400 and 400, sustained."""
    results = {"ours": rows(0, [0.4, 0.1, 0.5, 0.5]) + rows(1, [0.1, 0.4, 0.4, 0.4]),
               "base": rows(0, [0.0, 0.1, 0.2, 0.4]) + rows(1, [0.1, 0.1, 0.2, 0.5])}
    t = threshold_table(results, 0.3)
    first = speedup(t, "ours", "base", budget=400)
    assert first["value"] == (400 + 400) / (100 + 200) and first["bound"] == "exact"
    assert first["per_seed"][0]["ratio"] == 4.0 and first["per_seed"][1]["ratio"] == 2.0
    assert first["mean_difference_steps"] == 250.0 and first["p"] == 0.5  # d = [300, 200]: 2 of 4 patterns
    assert first["ci95"] == pytest.approx([2.0 + 0.075 * (8 / 3 - 2), 8 / 3 + 0.925 * (4 - 8 / 3)])
    assert first["resolved"] and first["resolved_by"] == "interval"
    sustained = speedup(t, "ours", "base", budget=400, crossing="sustained")
    assert sustained["value"] == 800 / (300 + 200)
    # with 500 prior transitions for ours: (400 + 400) / (600 + 700) < 1, the prior's steps outweigh the gain
    with_prior = speedup(t, "ours", "base", budget=400, prior_steps={"ours": 500})
    assert with_prior["value"] == 800 / 1300 and with_prior["prior_steps"] == {"ours": 500.0, "base": 0.0}
    grid = comparison(t, "ours", "base", 400, {"ours": 500})
    assert grid["sustained"]["with_prior"]["value"] == 800 / (800 + 700)
    assert comparison(t, "ours", "base", 400)["first"]["with_prior"] is None  # prior sizes not given
    with pytest.raises(ValueError, match="crossing"):
        speedup(t, "ours", "base", budget=400, crossing="last")


def test_censoring_sets_the_bound_and_can_block_a_resolution() -> None:
    results = {"ours": rows(0, [0.4, 0.4, 0.4]) + rows(1, [0.1, 0.4, 0.4]),
               "base": rows(0, [0.0, 0.1, 0.2]) + rows(1, [0.1, 0.1, 0.4])}
    t = threshold_table(results, 0.3)
    s = speedup(t, "ours", "base", budget=300)  # base s0 never: counted at 300, the budget
    assert s["value"] == (300 + 300) / (100 + 200) and s["bound"] == "lower" and s["lower_bound"]
    assert s["per_seed"][0]["base_censored"] and not s["per_seed"][0]["ours_censored"]
    flipped = speedup(t, "base", "ours", budget=300)  # our arm missed: no bound
    assert flipped["bound"] == "none" and flipped["value"] == 300 / 600
    never = speedup(threshold_table(results, 0.9), "ours", "base", budget=300)
    assert never["value"] is None and not never["resolved"]
    # ours faster on every seed by the interval, but ours missed on one seed: not resolved, and said why
    miss = {"ours": rows(0, [0.4, 0.4, 0.4]) + rows(1, [0.1, 0.1, 0.1]) + rows(2, [0.4, 0.4, 0.4]),
            "base": rows(0, [0.1, 0.1, 0.1]) + rows(1, [0.1, 0.1, 0.1]) + rows(2, [0.1, 0.1, 0.4])}
    m = speedup(threshold_table(miss, 0.3), "ours", "base", budget=300)
    assert m["bound"] == "none" and m["value"] > 1 and not m["resolved"] and m["censored_could_reverse"]


def test_report_writes_both_crossings_both_step_columns_and_every_run(tmp_path: Path) -> None:
    results = {"buffer_init": rows(0, [0.0, 0.4, 0.2, 0.6]) + rows(1, [0.1, 0.4, 0.5, 0.5]),
               "scratch": rows(0, [0.0, 0.0, 0.2, 0.4]) + rows(1, [0.0, 0.1, 0.1, 0.35])}
    replaced = {"arm": "scratch", "seed": 1, "status": "replaced", "why": "its machine was lost",
                "replaced_by": "a rerun", "rows": rows(1, [0.0, 0.0, 0.0])}
    note = {"arm": "scratch", "seed": 0, "status": "used", "note": "shared with another report"}
    report = write_report(results, tmp_path, 0.3, "demo", [("buffer_init", "scratch")], budget=400,
                          prior_steps={"buffer_init": 1000}, runs=[note, replaced],
                          baselines={"hold": 0.05, "random": 0.2})
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["arms"]["buffer_init"]["sustained"]["steps_to_threshold"] == {"0": 400, "1": 200}
    first = saved["comparisons"]["buffer_init vs scratch"]["first"]["without_prior"]
    assert saved["speedups"]["buffer_init vs scratch"] == first
    assert saved["prior_transitions"] == {"buffer_init": 1000.0, "scratch": 0.0}
    assert saved["baselines"] == {"hold": 0.05, "random": 0.2}
    listed = {(r["arm"], r["seed"], r["status"]): r for r in report["runs"]}
    assert listed["scratch", 0, "used"]["note"] == "shared with another report"
    assert listed["scratch", 1, "replaced"]["first_crossing"] is None
    assert listed["scratch", 1, "replaced"]["last_env_steps"] == 300
    md = (tmp_path / "results.md").read_text()
    assert "(dotted on the curves): hold 0.05, random 0.2." in md
    assert "| buffer_init | s0: 200, s1: 200 | 200 | 0 | 2/2 | s0: 400, s1: 200 | 300 | 2/2 |" in md
    assert "| first | with the prior's (+1000 buffer_init) |" in md and "| sustained | the runs' own |" in md
    replaced_row = ("| scratch | 1 | **replaced** | 300 | - | - | replaced by a rerun; why: its machine was "
                    "lost |")
    assert replaced_row in md
    assert (tmp_path / "environment.json").exists() and (tmp_path / "curves.png").stat().st_size > 0
    with pytest.raises(ValueError, match="no such run"):
        write_report(results, tmp_path / "bad", 0.3, "demo", [], budget=400,
                     runs=[{"arm": "scratch", "seed": 7, "status": "used"}])
