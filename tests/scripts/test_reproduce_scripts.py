"""The experiment scripts end to end at a tiny scale: every run trains, the prior arm waits for its prior,
both reports (success rate, final goal angle) are written."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
# the scripts default to compiled bf16
EAGER = ["--scale.policy.compile=false", "--scale.policy.bf16_matmul=false"]
TINY = [
    "--scale.episode_steps=10",
    "--scale.start_steps=10",
    "--scale.eval_every=20",
    "--scale.eval_episodes=1",
    "--scale.policy.batch_size=8",
    "--scale.jobs=1",
    "--prior_steps=20",
    "--steps=20",
    "--seeds=[0]",
    *EAGER,
]


def test_task_transfer_script_trains_every_arm_and_writes_both_reports(tmp_path: Path) -> None:
    out = tmp_path / "tt"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    subprocess.run(
        [sys.executable, str(REPO / "scripts" / "reproduce_task_transfer.py"), f"--output_dir={out}", *TINY],
        check=True,
        cwd=tmp_path,
        env=env,
        timeout=600,
    )
    for arm in ("pose_a", "buffer_init", "scratch"):
        assert (out / "runs" / arm / "seed0" / "done.json").exists()
    success = json.loads((out / "report" / "results.json").read_text())
    angle = json.loads((out / "report_angle" / "results.json").read_text())
    assert success["metric"] == "success_rate" and angle["metric"] == "final_angle_deg"
    assert set(success["arms"]) == set(angle["arms"]) == {"buffer_init", "scratch"}
    assert (out / "report_angle" / "curves.png").stat().st_size > 0


def test_task_transfer_script_trains_only_the_arms_asked_for(tmp_path: Path) -> None:
    """`--arms=[buffer_init]`: the Pose A prior and buffer init train, scratch does not and no report is
    written (it comes from report_from_eval_csv with scratch runs trained elsewhere); an unknown arm is
    refused."""
    out = tmp_path / "tt"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    script = str(REPO / "scripts" / "reproduce_task_transfer.py")
    subprocess.run([sys.executable, script, f"--output_dir={out}", *TINY, "--arms=[buffer_init]"],
                   check=True, cwd=tmp_path, env=env, timeout=600)
    assert (out / "runs" / "pose_a" / "seed0" / "done.json").exists()
    assert (out / "runs" / "buffer_init" / "seed0" / "eval.csv").exists()
    assert not (out / "runs" / "scratch").exists() and not (out / "report").exists()
    bad = subprocess.run([sys.executable, script, f"--output_dir={tmp_path / 'bad'}", "--arms=[pose_a]"],
                         cwd=tmp_path, env=env, timeout=120, capture_output=True, text=True)
    assert bad.returncode != 0 and "arms=['pose_a']" in bad.stderr
    assert not (tmp_path / "bad").exists()


def test_positive_control_script_reuses_the_same_tasks_replay_frozen(tmp_path: Path) -> None:
    out = tmp_path / "pc"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    tiny = [t.replace("--prior_steps", "--source_steps") for t in TINY]
    subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts" / "reproduce_positive_control.py"),
            f"--output_dir={out}",
            *tiny,
            "--seeds=[0,1]",
        ],
        check=True,
        cwd=tmp_path,
        env=env,
        timeout=600,
    )
    for arm, seed in (("source", 100), ("buffer_init", 0), ("scratch", 1)):
        assert (out / "runs" / arm / f"seed{seed}" / "done.json").exists()
    meta = json.loads(
        (out / "runs" / "buffer_init" / "seed0" / "replay" / "meta" / "reboot.json").read_text()
    )
    assert (
        meta["prior_sources"][0]["reward"] == "frozen"
        and "source/seed100" in meta["prior_sources"][0]["root"]
    )
    report = json.loads((out / "report" / "results.json").read_text())
    assert set(report["arms"]) == {"buffer_init", "scratch"}
    assert json.loads((out / "source.json").read_text())["source_steps"] == 20

    # the same arms on the finished source's replay, e.g. in other numerics: no second source run
    again = tmp_path / "pc_again"
    source_replay = out / "runs" / "source" / "seed100" / "replay"
    subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts" / "reproduce_positive_control.py"),
            f"--output_dir={again}",
            f"--source_replay={source_replay}",
            *tiny,
            "--scale.policy.compile=true",
            "--scale.policy.bf16_matmul=true",
            "--arms=[buffer_init]",
        ],
        check=True,
        cwd=tmp_path,
        env=env,
        timeout=600,
    )
    assert not (again / "runs" / "source").exists() and not (again / "runs" / "scratch").exists()
    meta = json.loads(
        (again / "runs" / "buffer_init" / "seed0" / "replay" / "meta" / "reboot.json").read_text()
    )
    assert meta["prior_sources"][0]["root"] == str(source_replay)
    assert json.loads((again / "source.json").read_text())["source_last_eval"]["env_steps"] == 20

    # and the numerics check reports both runs side by side, arm by arm, training nothing
    check = tmp_path / "check"
    subprocess.run([sys.executable, str(REPO / "scripts" / "check_numerics.py"), f"--output_dir={check}",
                    f"--positive_control=[{again},{out}]"], check=True, cwd=tmp_path, env=env, timeout=300)
    both = json.loads((check / "positive_control_angle" / "results.json").read_text())
    assert set(both["arms"]) == {
        "buffer_init_compiled_bf16",
        "scratch_float32_eager",
        "buffer_init_float32_eager",
    }
    assert set(both["speedups"]) == {"buffer_init_compiled_bf16 vs buffer_init_float32_eager",
                                     "buffer_init_float32_eager vs scratch_float32_eager"}
    assert not (check / "runs").exists()
    swapped = subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts" / "check_numerics.py"),
            f"--output_dir={check}",
            f"--positive_control=[{out},{again}]",
        ],
        cwd=tmp_path,
        env=env,
        timeout=300,
        capture_output=True,
        text=True,
    )
    assert swapped.returncode != 0 and "in that order" in swapped.stderr


def test_check_gpu_exits_cleanly_without_a_gpu_and_runs_its_paths_on_the_cpu(tmp_path: Path) -> None:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "CUDA_VISIBLE_DEVICES": "", "OMP_NUM_THREADS": "1"}
    script = str(REPO / "scripts" / "check_gpu.py")
    none = subprocess.run([sys.executable, script], check=True, cwd=tmp_path, env=env, timeout=120,
                          capture_output=True, text=True)
    assert json.loads(none.stdout.strip().splitlines()[-1])["gpu"] is False
    cpu = subprocess.run(
        [
            sys.executable,
            script,
            "--device=cpu",
            "--seconds=0.2",
            "--loop_steps=10",
            "--sizes",
            "64",
            "--batch_size=8",
            "--goal_frames=25",
        ],
        check=True,
        cwd=tmp_path,
        env=env,
        timeout=900,
        capture_output=True,
        text=True,
    )
    out = json.loads(cpu.stdout.strip().splitlines()[-1])
    assert out["learner_updates_per_s_64"] > 0 and out["vice_updates_per_s_64"] > 0
    assert out["loop"]["loop_final_eval"]["env_steps"] == 10


def test_reposition_script_drives_gym_runs_through_the_experiment_harness(tmp_path: Path) -> None:
    out = tmp_path / "rp"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts" / "reproduce_sim_reposition.py"),
            f"--output_dir={out}",
            "--env=Pendulum-v1",
            "--prior=learned",
            "--prior_steps=220",
            "--steps=120",
            "--start_steps=100",
            "--eval_every=60",
            "--eval_episodes=1",
            "--seeds=[0]",
            "--jobs=1",
            "--thresholds=[-2000]",
            "--policy.batch_size=8",
            "--policy.num_critics=2",
            "--policy.actor_hidden_dims=[8,8]",
            "--policy.critic_hidden_dims=[8,8]",
        ],
        check=True,
        cwd=tmp_path,
        env=env,
        timeout=600,
    )
    for arm, seed in (("prior", 100), ("scratch", 0), ("buffer_init", 0)):
        run = out / "runs" / arm / f"seed{seed}"
        assert (run / "done.json").exists()
        header = (run / "eval.csv").read_text().splitlines()[0].split(",")
        assert header[:3] == ["env_steps", "wall_s", "eval_return"]
    assert (out / "runs" / "prior" / "seed100" / "replay" / "meta" / "info.json").exists()
    report = json.loads((out / "report_-2000" / "results.json").read_text())
    assert report["metric"] == "eval_return" and set(report["arms"]) == {"buffer_init", "scratch"}


def test_numerics_check_script_compares_both_arms(tmp_path: Path) -> None:
    out = tmp_path / "nc"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts" / "check_numerics.py"),
            f"--output_dir={out}",
            "--steps=120",
            "--start_steps=100",
            "--eval_every=60",
            "--eval_episodes=1",
            "--seeds=[0]",
        ],
        check=True,
        cwd=tmp_path,
        env=env,
        timeout=900,
    )
    report = json.loads((out / "report" / "results.json").read_text())
    assert set(report["arms"]) == {"float32_eager", "compiled_bf16"} and report["metric"] == "eval_return"


def test_numerics_check_takes_another_candidate(tmp_path: Path) -> None:
    out = tmp_path / "compiled_float32"
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    script = str(REPO / "scripts" / "check_numerics.py")
    subprocess.run([sys.executable, script, f"--output_dir={out}", "--steps=120", "--start_steps=100",
                    "--eval_every=60", "--eval_episodes=1", "--seeds=[0]", "--candidate=compiled_float32"],
                   check=True, cwd=tmp_path, env=env, timeout=900)
    report = json.loads((out / "report" / "results.json").read_text())
    assert set(report["arms"]) == {"float32_eager", "compiled_float32"}
    saved = json.loads((out / "runs" / "compiled_float32" / "seed0" / "policy" / "config.json").read_text())
    assert saved["compile"] is True and not saved["bf16_matmul"]
    bad = subprocess.run(
        [sys.executable, script, f"--output_dir={out}", "--candidate=bf17"],
        cwd=tmp_path,
        env=env,
        timeout=300,
        capture_output=True,
        text=True,
    )
    assert bad.returncode != 0 and "candidate=bf17" in bad.stderr


def test_positive_control_with_the_scripted_experts_episodes_as_the_prior(tmp_path: Path) -> None:
    out = tmp_path / "pc"
    gait = {"gait": {"centre": [0.0] * 16, "amplitude": [0.2] * 16, "phase": [0.0] * 16, "period": 4}}
    (out / "runs").mkdir(parents=True)
    (out / "runs" / "rotation_gait.json").write_text(json.dumps(gait))  # a kept gait: no search
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    tiny = [t.replace("--prior_steps", "--source_steps") for t in TINY]
    subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts" / "reproduce_positive_control.py"),
            f"--output_dir={out}",
            "--source=scripted",
            *tiny,
        ],
        check=True,
        cwd=tmp_path,
        env=env,
        timeout=600,
    )
    assert not (out / "runs" / "source").exists()  # no RLPD source run
    source = json.loads((out / "source_scripted.json").read_text())
    assert source["source"] == "scripted" and source["source_replay_stats"]["transitions"] == 20
    meta = json.loads(
        (out / "runs" / "buffer_init_scripted" / "seed0" / "replay" / "meta" / "reboot.json").read_text()
    )
    assert meta["prior_sources"][0]["root"].endswith("source_scripted/seed100/replay")  # not a compared seed
    assert meta["prior_sources"][0]["reward"] == "frozen"
    report = json.loads((out / "report_scripted_angle" / "results.json").read_text())
    assert set(report["arms"]) == {"buffer_init_scripted", "scratch"}
    compared = json.loads((out / "report_scripted_angle" / "angle_comparison.json").read_text())
    assert "no seed spread" in compared["buffer_init_scripted vs scratch"]["in_words"]  # one seed per arm


def test_experiment_scripts_keep_their_scale_when_one_of_its_flags_is_given(monkeypatch) -> None:
    """draccus rebuilds a nested config from its class defaults once one of its flags is given: the scripts'
    scale is a preset class, so `--scale.jobs=1` leaves 20 evaluation starts every 1000 steps and the compiled
    bf16 learner."""
    import importlib

    import draccus

    monkeypatch.syspath_prepend(str(REPO / "scripts"))
    for name, cls in (("reproduce_positive_control", "PositiveControlConfig"),
                      ("reproduce_task_transfer", "TaskTransferConfig"),
                      ("reproduce_object_transfer", "ObjectTransferConfig"),
                      ("reproduce_ablations", "AblationConfig")):
        config = getattr(importlib.import_module(name), cls)
        for args in ([], ["--scale.jobs=1"], ["--scale.policy.batch_size=64"]):
            scale = draccus.parse(config, args=args).scale
            assert (scale.eval_every, scale.eval_episodes) == (1000, 20), (name, args)
            assert (
                scale.policy.compile and scale.policy.bf16_matmul and scale.policy.init_temperature == 0.01
            ), (name, args)


def test_object_transfer_script_can_leave_the_football_out(tmp_path: Path) -> None:
    """`--objects=[t_pipe]`: the 3-prong run and both T-pipe arms train, the T-pipe prior keeps the 3-prong's
    frozen rewards, no football run starts; an object list the football's prior cannot be built from is
    refused."""
    out = tmp_path / "ot"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    script = str(REPO / "scripts" / "reproduce_object_transfer.py")
    subprocess.run([sys.executable, script, f"--output_dir={out}", *TINY, "--objects=[t_pipe]"],
                   check=True, cwd=tmp_path, env=env, timeout=600)
    assert sorted(p.name for p in (out / "runs").iterdir() if p.is_dir()) == [
        "t_pipe_buffer_init", "t_pipe_scratch", "three_prong"]
    meta = json.loads(
        (out / "runs" / "t_pipe_buffer_init" / "seed0" / "replay" / "meta" / "reboot.json").read_text()
    )
    assert (
        meta["prior_sources"][0]["reward"] == "frozen"
        and "three_prong/seed0" in meta["prior_sources"][0]["root"]
    )
    assert set(json.loads((out / "t_pipe_angle" / "results.json").read_text())["arms"]) == {
        "t_pipe_buffer_init", "t_pipe_scratch"}
    assert not (out / "football").exists()
    refused = subprocess.run(
        [sys.executable, script, f"--output_dir={tmp_path / 'bad'}", "--objects=[football]"],
        cwd=tmp_path,
        env=env,
        timeout=300,
        capture_output=True,
        text=True,
    )
    assert refused.returncode != 0 and "objects=" in refused.stderr and not (tmp_path / "bad").exists()


def test_skill_script_trains_from_scratch_and_reports_against_the_baselines(tmp_path: Path) -> None:
    out = tmp_path / "skill"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    tiny = [a for a in TINY if not a.startswith("--prior_steps")] + ["--scale.numerics=as_set"]
    subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts" / "reproduce_skill.py"),
            f"--output_dir={out}",
            *tiny,
            "--arms=[scratch,expert_prior]",
            "--expert_prior_steps=20",
        ],
        check=True,
        cwd=tmp_path,
        env=env,
        timeout=600,
    )
    assert (out / "runs" / "scratch" / "seed0" / "done.json").exists()
    # the learner's positive control: the lookahead controller's replay as the prior, relabelled
    expert = json.loads((out / "expert" / "lookahead" / "done.json").read_text())
    assert expert["transitions"] == 20 and expert["episodes"] == 2
    meta = json.loads(
        (out / "runs" / "expert_prior" / "seed0" / "replay" / "meta" / "reboot.json").read_text()
    )
    assert meta["prior_sources"][0]["reward"] == "relabel"
    assert meta["prior_sources"][0]["root"].endswith("expert/lookahead/replay")
    # the critic probe scores the expert's actions with a run's checkpoint
    probe = subprocess.run([sys.executable, str(REPO / "scripts" / "probe_critic.py"),
                            f"--checkpoint={out / 'runs' / 'scratch' / 'seed0' / 'checkpoints' / 'last'}",
                            f"--probe={out / 'expert' / 'lookahead' / 'replay'}", "--states=10"],
                           check=True, cwd=tmp_path, env=env, timeout=300, capture_output=True, text=True)
    scores = json.loads(probe.stdout.strip().splitlines()[-1])
    assert scores["states"] == 10 and 0.0 <= scores["probe_beats_random"] <= 1.0
    report = json.loads((out / "report" / "results.json").read_text())
    assert report["metric"] == "success_rate" and report["threshold"] == 0.8
    assert set(report["baselines"]) == {"hold", "random"} and set(report["arms"]) == {
        "scratch",
        "expert_prior",
    }
    cached = json.loads((out / "baselines.json").read_text())
    # the protocol the baselines belong to: horizon, starts, action space
    assert (cached["episode_steps"], cached["episodes"], cached["joint_step_rad"]) == (10, 1, None)
