"""scripts/skill_progress.py snapshots a running experiment's evaluations without touching the runs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HEADER = "env_steps,wall_s,episodes,success_rate,any_success_rate,drop_rate,final_angle_deg,eval_episodes\n"


def test_snapshot_copies_eval_csvs_and_tables_each_seed(tmp_path: Path) -> None:
    runs = tmp_path / "exp"
    for seed, rows in ((0, ["5000,1000,30,0.10,0.2,0,30.0,50", "10000,2000,60,0.82,0.9,0,4.0,50"]),
                       (1, ["5000,1250,30,0.00,0.0,0,33.0,50"])):
        run = runs / "runs" / "scratch" / f"seed{seed}"
        run.mkdir(parents=True)
        (run / "eval.csv").write_text(HEADER + "\n".join(rows) + "\n")
    (runs / "baselines.json").write_text(json.dumps(
        {"task": "three_prong_pose_a", "episode_steps": 150, "episodes": 50,
         "success_rate": {"hold": 0.04, "random": 0.0}}))
    before = {p: p.read_bytes() for p in runs.rglob("*") if p.is_file()}
    out = tmp_path / "docs"
    subprocess.run([sys.executable, str(REPO / "scripts" / "skill_progress.py"), f"--runs={runs}",
                    f"--output_dir={out}"], check=True, capture_output=True)
    assert (out / "eval_csv" / "scratch_seed0.csv").read_bytes() == before[
        runs / "runs/scratch/seed0/eval.csv"
    ]
    assert (out / "progress.png").stat().st_size > 0 and (out / "baselines.json").exists()
    table = (out / "progress.md").read_text()
    assert "| scratch | 0 | 10000 | 0.82 | 4.0 | 0.82 (10000) | 10000 | 5.00 |" in table
    assert "| scratch | 1 | 5000 | 0.00 | 33.0 | 0.00 (5000) | not yet | 4.00 |" in table
    assert {p: p.read_bytes() for p in runs.rglob("*") if p.is_file()} == before  # the runs are untouched
