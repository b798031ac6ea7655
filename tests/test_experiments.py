"""The experiment harness's tables: steps to the threshold per seed, spread, speed-up and its lower-bound rule."""

from __future__ import annotations

import json
from pathlib import Path

from reboot_lerobot.rl.experiments import speedup, threshold_table, write_report


def rows(seed: int, curve: list[float], every: int = 100) -> list[dict[str, float]]:
    return [{"env_steps": float(every * (i + 1)), "wall_s": float(10 * (i + 1)), "success_rate": s,
             "seed": float(seed)} for i, s in enumerate(curve)]


RESULTS = {
    "buffer_init": rows(0, [0.0, 0.4, 0.6]) + rows(1, [0.1, 0.2, 0.5]),
    "scratch": rows(0, [0.0, 0.0, 0.2]) + rows(1, [0.0, 0.1, 0.35]),
}


def test_threshold_table_per_seed_and_spread() -> None:
    t = threshold_table(RESULTS, threshold=0.3)
    assert t["buffer_init"]["steps_to_threshold"] == {0: 200.0, 1: 300.0}
    assert t["buffer_init"]["mean"] == 250.0 and t["buffer_init"]["std"] == 50.0
    assert t["scratch"]["steps_to_threshold"] == {0: None, 1: 300.0} and t["scratch"]["reached"] == "1/2"
    assert t["buffer_init"]["wall_s"] == {0: 30.0, 1: 30.0}


def test_speedup_counts_misses_as_the_budget_and_says_when_it_is_a_lower_bound() -> None:
    t = threshold_table(RESULTS, threshold=0.3)
    s = speedup(t, "buffer_init", "scratch", budget=300)
    assert s["value"] == (300 + 300) / (200 + 300) and s["lower_bound"]
    none = speedup(t, "scratch", "buffer_init", budget=300)
    assert none["value"] == (200 + 300) / (300 + 300) and not none["lower_bound"]
    never = speedup(threshold_table(RESULTS, threshold=0.9), "buffer_init", "scratch", budget=300)
    assert never["value"] is None


def test_report_files(tmp_path: Path) -> None:
    report = write_report(RESULTS, tmp_path, 0.3, "demo", [("buffer_init", "scratch")], budget=300)
    assert (tmp_path / "curves.png").stat().st_size > 0
    assert json.loads((tmp_path / "results.json").read_text())["arms"]["scratch"]["reached"] == "1/2"
    md = (tmp_path / "results.md").read_text()
    assert "| buffer_init | s0: 200, s1: 300 | 250 | 50 | 2/2 |" in md and ">= 1.20x" in md
    assert report["speedups"]["buffer_init vs scratch"]["lower_bound"]
