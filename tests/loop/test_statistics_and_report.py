"""The experiment harness's tables: steps to the threshold per seed, spread, speed-up and its lower-bound
rule."""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path

import pytest

from reboot_lerobot.loop.report import write_report
from reboot_lerobot.loop.statistics import speedup, threshold_table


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


def test_speedup_counts_misses_at_the_runs_last_evaluation_and_says_which_bound_it_is() -> None:
    t = threshold_table(RESULTS, threshold=0.3)
    s = speedup(t, "buffer_init", "scratch", budget=300)
    assert s["value"] == (300 + 300) / (200 + 300) and s["lower_bound"] and s["bound"] == "lower"
    none = speedup(t, "scratch", "buffer_init", budget=300)  # our arm missed: counted too fast, no bound
    assert none["value"] == (200 + 300) / (300 + 300) and not none["lower_bound"] and none["bound"] == "none"
    # a baseline run that stopped at 200 of a 600 budget without crossing counts at 200, not 600: a lower
    # bound
    short = {"buffer_init": rows(0, [0.1, 0.4]) + rows(1, [0.4, 0.5]),
             "scratch": rows(0, [0.1, 0.1]) + rows(1, [0.1, 0.1, 0.1, 0.1, 0.1, 0.4])}
    cut = speedup(threshold_table(short, threshold=0.3), "buffer_init", "scratch", budget=600)
    assert cut["value"] == (200 + 600) / (200 + 100) and cut["bound"] == "lower"
    never = speedup(threshold_table(RESULTS, threshold=0.9), "buffer_init", "scratch", budget=300)
    assert never["value"] is None


def test_report_files(tmp_path: Path) -> None:
    report = write_report(RESULTS, tmp_path, 0.3, "demo", [("buffer_init", "scratch")], budget=300)
    assert (tmp_path / "curves.png").stat().st_size > 0
    assert json.loads((tmp_path / "results.json").read_text())["arms"]["scratch"]["reached"] == "1/2"
    md = (tmp_path / "results.md").read_text()
    assert "| buffer_init | s0: 200, s1: 300 | 250 | 50 | 2/2 |" in md and ">= 1.20x" in md
    assert report["speedups"]["buffer_init vs scratch"]["lower_bound"]
    flipped = write_report(
        RESULTS, tmp_path / "flipped", 0.3, "demo", [("scratch", "buffer_init")], budget=300
    )
    assert flipped["speedups"]["scratch vs buffer_init"]["bound"] == "none"
    assert "not a bound" in (tmp_path / "flipped" / "results.md").read_text()


def test_angle_thresholds_are_reached_from_above(tmp_path: Path) -> None:
    def angles(seed: int, curve: list[float]) -> list[dict[str, float]]:
        return [{"env_steps": 100.0 * (i + 1), "wall_s": 1.0, "final_angle_deg": a, "seed": float(seed)}
                for i, a in enumerate(curve)]

    results = {"buffer_init": angles(0, [30.0, 18.0, 12.0]), "scratch": angles(0, [31.0, float("nan"), 19.0])}
    t = threshold_table(results, threshold=20.0, metric="final_angle_deg")
    assert t["buffer_init"]["steps_to_threshold"] == {0: 200.0} and t["scratch"]["steps_to_threshold"] == {
        0: 300.0
    }
    write_report(
        results, tmp_path, 20.0, "angles", [("buffer_init", "scratch")], budget=300, metric="final_angle_deg"
    )
    assert "final_angle_deg <= 20" in (tmp_path / "results.md").read_text()


def test_runs_in_parallel_processes_write_their_runs_and_reuse_finished_ones(tmp_path: Path) -> None:
    """Real (tiny) reboot-train runs as tasks of a local Ray, one arm after another's, then a call that trains
    nothing."""
    import dataclasses

    from reboot_lerobot.loop.harness import Arm, grid, run_arms
    from reboot_lerobot.loop.scales import SimScale, sim_train_config

    scale = SimScale(episode_steps=10, start_steps=10, eval_every=20, eval_episodes=1,
                     policy=replace(SimScale().policy, batch_size=8))

    def make(task: str):
        def build(seed: int, out: Path):
            cfg = sim_train_config(scale, task, out, seed, 20, freeze_at_end=False)
            return dataclasses.replace(cfg, tensorboard=False)
        return build

    first, second = Arm("a", make("three_prong_pose_a")), Arm("b", make("three_prong_pose_b"), after="a")
    runs = grid([second, first], [3])  # listed first, but waits for "a"
    results = run_arms(runs, tmp_path, jobs=2)
    assert set(results) == {"a", "b"}
    for name in ("a", "b"):
        assert [(r["env_steps"], r["seed"]) for r in results[name]] == [(20.0, 3.0)]
    done = {n: (tmp_path / n / "seed3" / "done.json").stat().st_mtime_ns for n in ("a", "b")}
    started_b = (tmp_path / "b" / "seed3" / "worker.json").stat().st_mtime_ns  # written as its task starts
    assert done["a"] <= started_b  # b started only once a had finished
    assert run_arms(runs, tmp_path, jobs=2) == results
    assert {n: (tmp_path / n / "seed3" / "done.json").stat().st_mtime_ns for n in ("a", "b")} == done


def test_a_larger_budget_trains_finished_runs_on_and_a_smaller_one_reads_them_up_to_it(
    tmp_path: Path,
) -> None:
    """Extending an experiment: rerun with more steps and each finished in-hand run resumes from its last
    checkpoint (its old done.json kept aside, its frozen replay appended to and frozen again) instead of
    starting over; asking for fewer steps reuses the longer run's evaluations up to that budget. Runs that
    could not continue (a Gymnasium run, which starts over; an arm whose replay is another arm's prior) are
    refused before any file moves."""
    import dataclasses

    import pytest

    from reboot_lerobot.learner.gym_train import GymTrainConfig
    from reboot_lerobot.loop.harness import Arm, reopen_for_more_steps, run_arms
    from reboot_lerobot.loop.scales import SimScale, sim_train_config

    scale = SimScale(episode_steps=10, start_steps=10, eval_every=20, eval_episodes=1,
                     policy=replace(SimScale().policy, batch_size=8))

    def arm(steps: int, name: str = "a") -> Arm:
        return Arm(name, lambda seed, out: dataclasses.replace(
            sim_train_config(scale, "three_prong_pose_b", out, seed, steps), tensorboard=False))

    run = tmp_path / "a" / "seed0"
    first = run_arms([(arm(20), 0)], tmp_path, backend="inline")["a"]
    assert [r["env_steps"] for r in first] == [20.0]
    # an arm that comes after "a" makes "a" a producer: its runs are not extended under finished dependents
    with pytest.raises(ValueError, match="another arm's prior"):
        run_arms([(arm(40), 0), (Arm("b", arm(20).make, after="a"), 0)], tmp_path, backend="inline")
    assert (run / "done.json").exists()
    longer = run_arms([(arm(40), 0)], tmp_path, backend="inline")["a"]
    assert [r["env_steps"] for r in longer] == [20.0, 40.0]
    assert longer[0] == first[0]  # the first 20 steps were not trained again
    assert json.loads((run / "done.json").read_text())["env_steps"] == 40
    assert json.loads((run / "done_at_20.json").read_text())["env_steps"] == 20
    counters = json.loads((run / "checkpoints" / "last" / "counters.json").read_text())
    assert counters["env_steps"] == 40 and counters["episodes"] == 4
    info = json.loads((run / "replay" / "meta" / "info.json").read_text())
    # 11 frames each; appended after the freeze
    assert info["total_episodes"] == 4 and info["total_frames"] == 44
    frozen = json.loads((run / "replay" / "meta" / "reboot.json").read_text())["reward_provenance"]
    assert frozen["num_rows"] == 40 and frozen["previous"][0]["num_rows"] == 20  # frozen again, history kept
    assert [r["env_steps"] for r in run_arms([(arm(20), 0)], tmp_path, backend="inline")["a"]] == [20.0]
    assert (run / "done.json").exists() and not (run / "done_at_40.json").exists()  # nothing reopened

    gym_run = tmp_path / "gym"
    gym_run.mkdir()
    (gym_run / "done.json").write_text(json.dumps({"env_steps": 100}))
    with pytest.raises(ValueError, match="Gymnasium run starts over"):
        reopen_for_more_steps(
            {("gym", 0): (gym_run, GymTrainConfig(steps=200, output_dir=str(gym_run)))}, set()
        )
    assert (gym_run / "done.json").exists()


@pytest.mark.parametrize("jobs, seeds, chosen, in_background", [
    # one run left: a core is free
    (1, [0], None, None), (4, [0, 1, 2, 3], None, False), (4, [0], None, None),
    (4, [0, 1, 2, 3], True, True)])  # a choice in the config stays
def test_one_run_per_core_saves_its_episodes_in_the_loop(tmp_path: Path, monkeypatch, jobs, seeds, chosen,
                                                         in_background) -> None:
    """With a run on every core no core is left for a background dataset writer, so the harness turns it
    off."""
    from reboot_lerobot.loop import harness
    from reboot_lerobot.loop.harness import Arm, run_arms
    from reboot_lerobot.loop.scales import SimScale, sim_train_config

    monkeypatch.setattr(os, "cpu_count", lambda: 4)
    seen = []

    def fake_train(cfg) -> None:
        seen.append(cfg.write_in_background)
        cfg.out.mkdir(parents=True)
        (cfg.out / "eval.csv").write_text("env_steps,wall_s\n20,1.0\n")

    monkeypatch.setattr(harness, "train_to_done", fake_train)
    def make(seed: int, out: Path):
        return replace(
            sim_train_config(SimScale(), "three_prong_pose_b", out, seed, 20), write_in_background=chosen
        )

    run_arms([(Arm("a", make), s) for s in seeds], tmp_path, jobs=jobs, backend="inline")
    assert seen == [in_background] * len(seeds)
