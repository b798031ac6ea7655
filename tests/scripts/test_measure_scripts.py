"""The two simulator measurement scripts run end to end at a tiny scale and write what their READMEs cite."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _run(*args: str) -> dict:
    out = subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_solvability_writes_traces_baselines_and_its_environment(tmp_path) -> None:
    summary = _run("scripts/measure_skill_solvability.py", "--task", "football", "--episodes", "2",
                   "--max-steps", "6", "--candidates", "2", "--lookahead", "1", "--output_dir", str(tmp_path))
    assert summary["task"] == "football" and set(summary["first_horizon_with_success_ge_0.9"]) == {
        "lookahead", "hold", "random"}
    folder = tmp_path / "football"
    report = json.loads((folder / "results.json").read_text())
    assert set(report["by_horizon"]["lookahead"]) == {"6"}  # only horizons up to max-steps
    assert json.loads((folder / "environment.json").read_text())["packages"]["mujoco"]
    assert (folder / "success_vs_horizon.png").stat().st_size > 0 and (folder / "traces.npz").exists()


def test_engine_fingerprint_names_release_and_commit(tmp_path) -> None:
    fp = _run("scripts/measure_sim_engine.py", "--fingerprint-only", "--output_dir", str(tmp_path))
    assert set(fp["objects"]) == {"three_prong", "t_pipe", "football"} and "commit" in fp
    assert (tmp_path / f"trajectory-mujoco-{fp['mujoco']}.json").exists()


def test_bad_sizes_are_refused_naming_the_flag() -> None:
    out = subprocess.run([sys.executable, "scripts/measure_skill_solvability.py", "--task", "football",
                          "--episodes", "0"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "--episodes=0" in out.stderr
