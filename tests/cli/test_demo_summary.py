"""The demo's scale-resolvable comparison: mean final goal angle per seed, the arms' difference against the
seed spread, and a sentence that says which of the two it is."""

from __future__ import annotations

from reboot_lerobot.loop.statistics import angle_comparison, mean_over_run_comparison


def _rows(seed: int, angles: list[float]) -> list[dict[str, float]]:
    return [
        {"seed": float(seed), "env_steps": 500.0 * (i + 1), "final_angle_deg": a}
        for i, a in enumerate(angles)
    ]


def test_difference_larger_than_the_spread_is_called_out():
    results = {"buffer_init": _rows(0, [30, 20, 10]) + _rows(1, [30, 22, 12]),
               "scratch": _rows(0, [30, 30, 30]) + _rows(1, [31, 31, 31])}
    out = angle_comparison(results)
    assert out["per_seed"]["buffer_init"] == {0: 20.0, 1: 21.33}
    assert out["scratch_minus_buffer_init"] > 9 and out["in_words"].startswith("buffer init keeps")


def test_difference_within_the_spread_says_the_arms_are_not_told_apart():
    results = {"buffer_init": _rows(0, [20]) + _rows(1, [30]), "scratch": _rows(0, [24]) + _rows(1, [27])}
    assert "cannot tell the arms apart" in angle_comparison(results)["in_words"]


def test_one_seed_per_arm_has_no_spread_to_judge_by():
    rows = {
        "buffer_init": [{"seed": 0.0, "final_angle_deg": 30.0}],
        "scratch": [{"seed": 0.0, "final_angle_deg": 31.0}],
    }
    assert "no seed spread" in angle_comparison(rows)["in_words"]


def test_returns_compare_higher_is_better_and_pair_the_shared_seeds():
    """Evaluation returns (higher is better): a constant per-seed lead smaller than the spread between seeds
    is within the spread, yet the paired difference shows it exactly (zero standard error)."""
    def rows(seed: int, values: list[float]) -> list[dict[str, float]]:
        return [{"seed": float(seed), "eval_return": v} for v in values]

    results = {"compiled_bf16": rows(0, [-900, -700]) + rows(1, [-500, -300]) + rows(2, [-1000, -800]),
               "float32_eager": rows(0, [-910, -710]) + rows(1, [-510, -310]) + rows(2, [-1010, -810])}
    out = mean_over_run_comparison(results, "compiled_bf16", "float32_eager", "eval_return")
    assert out["compiled_bf16_minus_float32_eager"] == 10.0
    paired = out["paired"]
    assert {k: paired[k] for k in ("seeds", "mean_difference", "standard_error", "ci95")} == {
        "seeds": [0, 1, 2], "mean_difference": 10.0, "standard_error": 0.0, "ci95": [10.0, 10.0]}
    # 3 seeds: the sign-flip test cannot go below 2/8; the paired interval, [10, 10], excludes 0
    assert paired["p"] == 0.25 and paired["resolved"] and paired["resolved_by"] == "interval"
    assert "within the seed spread" in out["in_words"]
    assert "+10.0 (positive: compiled bf16 better" in out["in_words"]
    assert "resolved by the paired interval" in out["in_words"]
