"""The experiment scripts end to end at a tiny scale: every run trains, the prior arm waits for its prior, both
reports (success rate, final goal angle) are written."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TINY = ["--scale.episode_steps=10", "--scale.start_steps=10", "--scale.eval_every=20", "--scale.eval_episodes=1",
        "--scale.batch_size=8", "--scale.jobs=1", "--prior_steps=20", "--steps=20", "--seeds=[0]"]


def test_task_transfer_script_trains_every_arm_and_writes_both_reports(tmp_path: Path) -> None:
    out = tmp_path / "tt"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    subprocess.run([sys.executable, str(REPO / "scripts" / "reproduce_task_transfer.py"), f"--output_dir={out}",
                    *TINY], check=True, cwd=tmp_path, env=env, timeout=600)
    for arm in ("pose_a", "buffer_init", "scratch"):
        assert (out / "runs" / arm / "seed0" / "done.json").exists()
    success = json.loads((out / "report" / "results.json").read_text())
    angle = json.loads((out / "report_angle" / "results.json").read_text())
    assert success["metric"] == "success_rate" and angle["metric"] == "final_angle_deg"
    assert set(success["arms"]) == set(angle["arms"]) == {"buffer_init", "scratch"}
    assert (out / "report_angle" / "curves.png").stat().st_size > 0


def test_positive_control_script_reuses_the_same_tasks_replay_frozen(tmp_path: Path) -> None:
    out = tmp_path / "pc"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    tiny = [t.replace("--prior_steps", "--source_steps") for t in TINY]
    subprocess.run([sys.executable, str(REPO / "scripts" / "reproduce_positive_control.py"), f"--output_dir={out}",
                    *tiny, "--scale.jobs=1", "--scale.compile=false", "--scale.bf16_matmul=false", "--seeds=[0,1]"],
                   check=True, cwd=tmp_path, env=env, timeout=600)
    for arm, seed in (("source", 100), ("buffer_init", 0), ("scratch", 1)):
        assert (out / "runs" / arm / f"seed{seed}" / "done.json").exists()
    meta = json.loads((out / "runs" / "buffer_init" / "seed0" / "replay" / "meta" / "reboot.json").read_text())
    assert meta["prior_sources"][0]["reward"] == "frozen" and "source/seed100" in meta["prior_sources"][0]["root"]
    report = json.loads((out / "report" / "results.json").read_text())
    assert set(report["arms"]) == {"buffer_init", "scratch"}
    assert json.loads((out / "source.json").read_text())["source_steps"] == 20


def test_check_gpu_exits_cleanly_without_a_gpu_and_runs_its_paths_on_the_cpu(tmp_path: Path) -> None:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "CUDA_VISIBLE_DEVICES": "", "OMP_NUM_THREADS": "1"}
    script = str(REPO / "scripts" / "check_gpu.py")
    none = subprocess.run([sys.executable, script], check=True, cwd=tmp_path, env=env, timeout=120,
                          capture_output=True, text=True)
    assert json.loads(none.stdout.strip().splitlines()[-1])["gpu"] is False
    cpu = subprocess.run([sys.executable, script, "--device=cpu", "--seconds=0.2", "--loop_steps=10", "--sizes", "64",
                          "--batch_size=8", "--goal_frames=25"], check=True, cwd=tmp_path, env=env, timeout=900, capture_output=True,
                         text=True)
    out = json.loads(cpu.stdout.strip().splitlines()[-1])
    assert out["learner_updates_per_s_64"] > 0 and out["vice_updates_per_s_64"] > 0
    assert out["loop"]["loop_final_eval"]["env_steps"] == 10
