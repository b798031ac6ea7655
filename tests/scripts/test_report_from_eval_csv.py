"""Reports rebuilt from eval CSVs alone: the same tables as the experiment scripts, runs short of the budget
said."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HEADER = "env_steps,wall_s,episodes,success_rate,any_success_rate,drop_rate,final_angle_deg,eval_episodes\n"


def _csv(path: Path, angles: list[float], success: list[float]) -> Path:
    lines = [f"{1000 * (i + 1)},{10.0 * (i + 1)},{25 * (i + 1)},{s},{s},0,{a},20\n"
             for i, (a, s) in enumerate(zip(angles, success))]
    path.write_text(HEADER + "".join(lines))
    return path


def _report(tmp_path: Path, runs: list[str], budget: int) -> subprocess.CompletedProcess:
    flags = [r for r in runs if r.startswith("--")]
    runs = [r for r in runs if not r.startswith("--")]
    return subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts" / "report_from_eval_csv.py"),
            f"--output_dir={tmp_path / 'report'}",
            f"--budget={budget}",
            f"--runs=[{','.join(runs)}]",
            *flags,
        ],
        cwd=tmp_path,
        env={**os.environ, "HF_HUB_OFFLINE": "1"},
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_report_from_csvs_counts_steps_per_seed_and_names_the_runs_short_of_the_budget(
    tmp_path: Path,
) -> None:
    c = {
        "buffer_init:0": _csv(tmp_path / "b0.csv", [30, 24, 20, 18, 15], [0.1, 0.2, 0.3, 0.4, 0.5]),
        "scratch:0": _csv(tmp_path / "s0.csv", [31, 30, 29, 24, 22], [0.1, 0.1, 0.2, 0.3, 0.3]),
        "buffer_init:1": _csv(tmp_path / "b1.csv", [29, 26, 23], [0.1, 0.2, 0.2]),  # stopped at 3000
        "scratch:1": _csv(tmp_path / "s1.csv", [32, 30, 28, 24], [0.1, 0.1, 0.1, 0.1]),  # cut at b1's 3000
    }
    done = _report(tmp_path, [f"{k}={v}" for k, v in c.items()] + ['--title="Pose B: same-task prior"'],
                   budget=4000)  # seed 0's 5000 row is past it
    assert done.returncode == 0, done.stderr
    angle = json.loads((tmp_path / "report_angle" / "results.json").read_text())
    assert angle["arms"]["buffer_init"]["steps_to_threshold"] == {"0": 2000, "1": 3000}
    assert angle["arms"]["scratch"]["steps_to_threshold"] == {"0": 4000, "1": None}
    speedup = angle["speedups"]["buffer_init vs scratch"]
    # scratch s1 (cut at 3000 with its seed's buffer init run) counts at 3000: a lower bound
    assert speedup["bound"] == "lower" and abs(speedup["value"] - 7000 / 5000) < 1e-9
    success = json.loads((tmp_path / "report" / "results.json").read_text())
    assert success["arms"]["buffer_init"]["steps_to_threshold"] == {"0": 3000, "1": None}
    assert success["speedups"]["buffer_init vs scratch"]["bound"] == "none"  # buffer init s1 missed
    assert {(r["arm"], r["seed"]) for r in angle["coverage"] if r["short_of_budget"]} == {("buffer_init", 1),
                                                                                         ("scratch", 1)}
    coverage = json.loads((tmp_path / "report" / "coverage.json").read_text())
    assert {(r["arm"], r["seed"]) for r in coverage["runs"] if r["short_of_budget"]} == {("buffer_init", 1),
                                                                                         ("scratch", 1)}
    md = (tmp_path / "report_angle" / "results.md").read_text()
    assert md.startswith("# Pose B: same-task prior\n") and "scratch seed 1: last evaluation at 3000" in md
    paired = json.loads((tmp_path / "report_angle" / "angle_comparison.json").read_text())
    assert set(paired) == {"buffer_init vs scratch"}


def test_report_from_csvs_gives_both_crossings_the_prior_steps_and_every_run_listed(tmp_path: Path) -> None:
    c = {"buffer_init:0": _csv(tmp_path / "b0.csv", [30, 24, 27, 22], [0.1, 0.2, 0.3, 0.4]),
         "buffer_init:1": _csv(tmp_path / "b1.csv", [30, 24, 23, 22], [0.1, 0.2, 0.3, 0.4]),
         "scratch:0": _csv(tmp_path / "s0.csv", [31, 30, 29, 24], [0.1, 0.1, 0.2, 0.3]),
         "scratch:1": _csv(tmp_path / "s1.csv", [31, 30, 24, 24], [0.1, 0.1, 0.2, 0.3])}
    _csv(tmp_path / "old_s1.csv", [31, 30, 29], [0.1, 0.1, 0.1])
    (tmp_path / "replaced_runs.json").write_text(json.dumps({"runs": [  # found in the folder above output_dir
        {"arm": "scratch", "seed": 1, "status": "replaced", "eval_csv": "old_s1.csv",
         "why": "its machine was lost"},
        {"arm": "scratch", "seed": 0, "status": "used", "note": "shared"}]}))
    done = _report(tmp_path, [f"{k}={v}" for k, v in c.items()] + ["--prior_transitions={buffer_init: 1000}"],
                   budget=4000)
    assert done.returncode == 0, done.stderr
    angle = json.loads((tmp_path / "report_angle" / "results.json").read_text())
    assert angle["arms"]["buffer_init"]["steps_to_threshold"] == {"0": 2000, "1": 2000}
    assert angle["arms"]["buffer_init"]["sustained"]["steps_to_threshold"] == {"0": 4000, "1": 2000}
    both = angle["comparisons"]["buffer_init vs scratch"]
    assert both["first"]["without_prior"]["value"] == (4000 + 3000) / (2000 + 2000)
    assert both["sustained"]["without_prior"]["value"] == (4000 + 3000) / (4000 + 2000)
    assert both["first"]["with_prior"]["value"] == (4000 + 3000) / (3000 + 3000)
    runs = {(r["arm"], r["seed"], r["status"]): r for r in angle["runs"]}
    assert runs["scratch", 1, "replaced"]["first_crossing"] is None
    assert runs["scratch", 0, "used"]["note"] == "shared"
    md = (tmp_path / "report_angle" / "results.md").read_text()
    assert "| scratch | 1 | **replaced** | 3000 | - | - | why: its machine was lost |" in md
    bad = _report(tmp_path, [f"{k}={v}" for k, v in c.items()] + ["--prior_transitions={buffer: 1000}"],
                  budget=4000)
    assert bad.returncode != 0 and "prior_transitions names" in bad.stderr


def test_report_from_csvs_refuses_a_bad_entry_before_writing_anything(tmp_path: Path) -> None:
    ok = _csv(tmp_path / "b0.csv", [30, 24], [0.1, 0.2])
    for runs, says in (([f"buffer_init0={ok}", f"scratch:0={ok}"], "<arm>:<seed>=<path"),
                       ([f"buffer_init:0={ok}", f"scratch:0={tmp_path / 'missing.csv'}"], "is not a file"),
                       ([f"buffer_init:0={ok}", f"buffer_init:1={ok}"], "both ours"),
                       ([f"buffer_init:0={ok}", f"scratch:0={ok}", "--title=Pose B: prior"], "quote it")):
        done = _report(tmp_path, runs, budget=2000)
        assert done.returncode != 0 and says in done.stderr
        assert not (tmp_path / "report").exists()
