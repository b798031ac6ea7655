"""`reboot-demo` (`make demo`): the whole simulated REBOOT pipeline at a small default scale, end to end.

    1. scripted rollouts of every sim task (frames to look at)
    2. reset demonstrations from the scripted pick-up expert (3-prong + T-pipe)
    3. behaviour-cloned reset policies (multi-object and 3-prong) with lerobot-train, and their sim evaluation
    4. goal images for Pose A and Pose B (the paper's procedure)
    5. task A (3-prong Pose A) from scratch
    6. a VICE classifier on A's goals vs A's replay, and A's rewards frozen with it
    7. task B (Pose B) with the buffer initialised from A, and task B from scratch, side by side
    8. the positive control this scale resolves: Pendulum-v1 with its own earlier replay as the prior, buffer
       init vs scratch on 3 seeds (at 1500 steps the hand's two arms cannot yet be told apart)
    9. summary table, curves, `outputs/demo/summary.json`

At the CPU default the in-hand learner sees the privileged object state and the simulator's ground-truth
reward (learning from pixels with VICE rewards is configured for a GPU: `--pixels=true`); everything else is
the real pipeline. Each stage is skipped when its output exists, so a rerun resumes where it stopped.
"""

import json
import logging
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import draccus

import reboot_lerobot  # noqa: F401  (headless GL defaults before mujoco)
import reboot_lerobot.hand  # noqa: F401
from reboot_lerobot.cli.entry import run_cli
from reboot_lerobot.learner.policy_config import SimExperimentRLPDConfig
from reboot_lerobot.loop.config import PriorSourceConfig
from reboot_lerobot.loop.gym_experiments import GymBufferInitScale, gym_buffer_init_runs
from reboot_lerobot.loop.harness import Arm, run_arm, run_arms
from reboot_lerobot.loop.report import write_report
from reboot_lerobot.loop.scales import SimScale, sim_train_config
from reboot_lerobot.loop.statistics import angle_comparison
from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig

logger = logging.getLogger(__name__)


@dataclass
class DemoRLPDConfig(SimExperimentRLPDConfig):
    """The demo's RLPD: batch 128 (the paper's 256 halves the CPU demo's pace) and the sim experiments' 0.01
    temperature, which lets the policy move the object within the demo's 1500 steps."""

    batch_size: int = 128


@dataclass
class DemoConfig:
    output_dir: str = "outputs/demo"
    image_size: int = 64
    # Reset stage
    demos_three_prong: int = 16
    demos_t_pipe: int = 6
    reset_train_steps: int = 200
    reset_eval_episodes: int = 6
    # Goal images (the paper: 400 per task, 25 per round)
    goal_frames: int = 400
    # In-hand RL
    task_a: str = "three_prong_pose_a"
    task_b: str = "three_prong_pose_b"
    steps_a: int = 2000
    steps_b: int = 1500
    seeds_b: list[int] = field(default_factory=lambda: [0, 1])
    episode_steps: int = 40
    start_steps: int = 400
    eval_every: int = 500
    eval_episodes: int = 10
    threshold: float = 0.3  # success rate that counts as "learned" (rarely reached at the default scale)
    # The demo's scale-resolvable comparison: the mean final goal angle over every evaluation of a run (lower
    # is better; the area under its curve divided by its length), per seed, for both arms.
    angle_threshold: float = 25.0
    # The in-hand runs' RLPD config (--policy.*, e.g. --policy.batch_size=256 for the paper's); its device is --device.
    policy: DemoRLPDConfig = field(default_factory=DemoRLPDConfig)
    # VICE on task A (reward freezing)
    vice_steps: int = 60
    vice_batch: int = 64
    # The positive control the demo's scale resolves (stage 8): Pendulum-v1, the replay of a 3000-step run on the
    # same task as the prior, buffer init vs scratch per seed, steps to an evaluation return >= control_threshold
    control: GymBufferInitScale = field(default_factory=GymBufferInitScale)
    control_seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    control_threshold: float = -400.0  # a random policy returns about -1200, a solved one about -150
    # GPU configuration: learn from both cameras with VICE rewards instead of state + ground truth.
    pixels: bool = False
    device: str = "cpu"

    @property
    def out(self) -> Path:
        return Path(self.output_dir)


def _stage(name: str, done: Path, fn) -> None:
    if done.exists():
        print(f"[demo] {name}: done before, skipped ({done})")
        return
    t0 = time.perf_counter()
    print(f"[demo] {name} ...", flush=True)
    fn()
    print(f"[demo] {name}: {time.perf_counter() - t0:.0f} s", flush=True)


def _rollouts(cfg: DemoConfig) -> None:
    from reboot_lerobot.cli.sim_rollout import SimRolloutConfig, rollout

    rollout(SimRolloutConfig(output_dir=str(cfg.out / "sim_rollout"), image_size=cfg.image_size))


def _record(cfg: DemoConfig) -> None:
    from reboot_lerobot.cli.record import DemoDatasetConfig, RecordResetConfig, run

    for obj, n, first in (("three_prong", cfg.demos_three_prong, True), ("t_pipe", cfg.demos_t_pipe, False)):
        run(RecordResetConfig(robot=RebootHandSimConfig(object=obj, start="table", image_size=cfg.image_size),
                              dataset=DemoDatasetConfig(root=cfg.out / "reset_demos"), num_episodes=n,
                              first_object=first))


def _train_reset(cfg: DemoConfig) -> None:
    from reboot_lerobot.cli.train_reset import ResetDemosConfig, TrainResetConfig, run

    run(TrainResetConfig(dataset=ResetDemosConfig(root=cfg.out / "reset_demos"), object="three_prong",
                         output_dir=cfg.out / "reset_policies", steps=cfg.reset_train_steps, overwrite=True,
                         device=cfg.device))


def _eval_reset(cfg: DemoConfig) -> None:
    from reboot_lerobot.cli.eval_reset import EvalResetConfig, run

    policies = cfg.out / "reset_policies"
    run(
        EvalResetConfig(
            multi_object=policies / "multi_object",
            single_object=policies / "single_object_three_prong",
            single_object_for="three_prong",
            objects=["three_prong"],
            trials=cfg.reset_eval_episodes,
            output_dir=cfg.out / "reset_eval",
            device=cfg.device,
        )
    )


def _goals(cfg: DemoConfig) -> None:
    from reboot_lerobot.cli.collect_goals import CollectGoalsConfig, collect

    for task in (cfg.task_a, cfg.task_b):
        collect(CollectGoalsConfig(robot=RebootHandSimConfig(object="three_prong", image_size=cfg.image_size),
                                   task=task, root=str(cfg.out / "goals" / task), num_frames=cfg.goal_frames))


def _scale(cfg: DemoConfig) -> SimScale:
    return SimScale(image_size=cfg.image_size, episode_steps=cfg.episode_steps, start_steps=cfg.start_steps,
                    eval_every=cfg.eval_every, eval_episodes=cfg.eval_episodes, pixels=cfg.pixels,
                    goals_root=str(cfg.out / "goals"), policy=replace(cfg.policy, device=cfg.device))


def _task_a(cfg: DemoConfig) -> None:
    run_arm(
        Arm("task_a", lambda seed, out: sim_train_config(_scale(cfg), cfg.task_a, out, seed, cfg.steps_a)),
        [0],
        cfg.out / "runs",
    )


def _vice_and_freeze(cfg: DemoConfig) -> None:
    from reboot_lerobot.cli.freeze_rewards import FreezeConfig, freeze
    from reboot_lerobot.cli.train_vice import TrainViceConfig, train_vice
    from reboot_lerobot.rewards.frames import DatasetRef

    replay = cfg.out / "runs" / "task_a" / "seed0" / "replay"
    vice_dir = cfg.out / "vice" / cfg.task_a
    record = train_vice(TrainViceConfig(goal=DatasetRef(root=str(cfg.out / "goals" / cfg.task_a)),
                                        negatives=[DatasetRef(root=str(replay))], output_dir=str(vice_dir),
                                        steps=cfg.vice_steps, goals_per_batch=cfg.vice_batch,
                                        replay_per_batch=cfg.vice_batch, device=cfg.device))
    freeze(FreezeConfig(root=str(replay), checkpoint=str(vice_dir / "pretrained_model"), refreeze=True))
    (cfg.out / "vice" / "done.json").write_text(json.dumps(record, default=str))


def _task_b(cfg: DemoConfig) -> dict:
    prior_root = cfg.out / "runs" / "task_a" / "seed0" / "replay"
    arms = [
        Arm("buffer_init", lambda seed, out: sim_train_config(
            _scale(cfg), cfg.task_b, out, seed, cfg.steps_b,
            prior=[PriorSourceConfig(root=str(prior_root), reward="relabel")])),
        Arm("scratch", lambda seed, out: sim_train_config(_scale(cfg), cfg.task_b, out, seed, cfg.steps_b)),
    ]
    results = {arm.name: run_arm(arm, cfg.seeds_b, cfg.out / "runs") for arm in arms}
    title = f"{cfg.task_b}: buffer initialisation from {cfg.task_a} vs from scratch"
    report = write_report(results, cfg.out / "report", cfg.threshold, title, [("buffer_init", "scratch")],
                          budget=cfg.steps_b)
    write_report(results, cfg.out / "report_angle", cfg.angle_threshold, title, [("buffer_init", "scratch")],
                 budget=cfg.steps_b, metric="final_angle_deg")
    report["angle_comparison"] = angle_comparison(
        results, note="neither arm's policy is expected to have learned the task yet",
        one_seed_hint="run --seeds_b with two or more seeds")
    return report


def _positive_control(cfg: DemoConfig) -> dict:
    """Buffer init vs scratch on Pendulum-v1 with a same-task prior, one run after another in this process."""
    root = cfg.out / "positive_control" / "runs"
    rows = run_arms(
        gym_buffer_init_runs(cfg.control, cfg.control_seeds, root), root, jobs=1, backend="inline"
    )
    results = {name: rows[name] for name in ("buffer_init", "scratch")}
    title = f"{cfg.control.env}: buffer init with its own {cfg.control.prior_steps}-step replay vs scratch"
    report = write_report(results, cfg.out / "positive_control" / "report", cfg.control_threshold, title,
                          [("buffer_init", "scratch")], budget=cfg.control.steps, metric="eval_return")
    speedup = report["speedups"]["buffer_init vs scratch"]
    return {
        "env": cfg.control.env,
        "prior": f"the replay of a {cfg.control.prior_steps}-step run on the same task (seed "
                 f"{cfg.control.prior_seed})",
        "threshold": f"evaluation return >= {cfg.control_threshold:g}",
        "budget_env_steps": cfg.control.steps,
        "seeds": cfg.control_seeds,
        "steps_to_threshold_per_seed": {name: report["arms"][name]["steps_to_threshold"] for name in results},
        "speedup": speedup["value"],
        "speedup_is_lower_bound": speedup["lower_bound"],
        "ci95": speedup.get("ci95"),
        "resolved": positive_control_resolved(speedup),
        "in_words": positive_control_in_words(speedup, cfg.control_threshold, len(cfg.control_seeds)),
    }


def positive_control_resolved(speedup: dict) -> bool:
    """Buffer init reaches the threshold sooner than scratch beyond the bootstrap interval (a coarse one at 3
    seeds: a smoke check that the prior-data path works, not a 95 % result)."""
    ci = speedup.get("ci95")
    return speedup["value"] is not None and ci is not None and ci[0] > 1.0 and speedup.get("bound") != "none"


def positive_control_in_words(speedup: dict, threshold: float, seeds: int) -> str:
    """What the positive control's speed-up says, with the interval that decides whether it is resolved."""
    what = f"return >= {threshold:g}"
    if speedup["value"] is None:
        return (f"buffer init never reached {what}: with its own task's replay as the prior it must, so the "
                f"prior-data path is broken or the budget is too short")
    ci = speedup.get("ci95")
    ratio = f"{'at least ' if speedup['lower_bound'] else ''}{speedup['value']:.2f}x"
    if speedup.get("bound") == "none":
        return (
            f"buffer init missed {what} on some seed, so its {ratio} is no bound: give the runs more steps "
            f"(--control.steps)"
        )
    if ci is None:
        return (
            f"buffer init reaches {what} {ratio} as fast as scratch on one seed: no interval to judge it by"
        )
    interval = f"95 % bootstrap interval over {seeds} seeds {ci[0]:.2f}-{ci[1]:.2f}x"
    if ci[0] > 1.0:
        return (
            f"buffer init reaches {what} {ratio} sooner than scratch ({interval}): the prior-data path "
            "works. "
            f"How much the paper's priors buy on the hand is measured at scale in docs/results/"
        )
    if ci[1] < 1.0:
        return (
            f"buffer init reaches {what} slower than scratch ({ratio} as fast; {interval}): with its own "
            "task's "
            f"replay as the prior it must not, so the prior-data path is suspect"
        )
    return (
        f"buffer init reaches {what} {ratio} as fast as scratch ({interval}, which includes 1): not resolved"
    )


def _summary(cfg: DemoConfig, report: dict, control: dict, stage_seconds: dict[str, float]) -> dict:
    arms = report["arms"]
    summary = {
        "positive_control": control,
        "angle_comparison": report["angle_comparison"],
        "threshold": cfg.threshold,
        "steps_to_threshold": {name: arms[name]["mean"] for name in ("buffer_init", "scratch")},
        "steps_to_threshold_per_seed": {
            name: arms[name]["steps_to_threshold"] for name in ("buffer_init", "scratch")
        },
        "reached": {name: arms[name]["reached"] for name in ("buffer_init", "scratch")},
        "speedup": report["speedups"]["buffer_init vs scratch"]["value"],
        "speedup_is_lower_bound": report["speedups"]["buffer_init vs scratch"]["lower_bound"],
        "speedup_means": (
            f"steps to success {cfg.threshold} on {cfg.eval_episodes} evaluation starts, which move in "
            f"steps of {1 / cfg.eval_episodes:g} and count starts already within 5 deg as successes: "
            f"at this scale a crossing is evaluation noise; angle_comparison is what the scale "
            f"resolves"
        ),
        "budget_env_steps": cfg.steps_b,
        "seeds": cfg.seeds_b,
        "observation": "pixels + VICE" if cfg.pixels else "object state + ground-truth reward",
        "stage_seconds": stage_seconds,
    }
    (cfg.out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def demo(cfg: DemoConfig) -> dict:
    cfg.out.mkdir(parents=True, exist_ok=True)
    seconds: dict[str, float] = {}
    marks = cfg.out / "stages"
    marks.mkdir(exist_ok=True)

    def staged(name: str, fn) -> None:
        done = marks / f"{name}.done"
        t0 = time.perf_counter()
        _stage(name, done, lambda: fn(cfg))
        if not done.exists():
            done.write_text("ok")
            seconds[name] = round(time.perf_counter() - t0, 1)

    staged("1_sim_rollouts", _rollouts)
    staged("2_reset_demos", _record)
    staged("3a_reset_policies", _train_reset)
    staged("3b_reset_eval", _eval_reset)
    staged("4_goal_images", _goals)
    staged("5_task_a", _task_a)
    staged("6_vice_freeze", _vice_and_freeze)
    t0 = time.perf_counter()
    print("[demo] 7_task_b (buffer_init vs scratch) ...", flush=True)
    report = _task_b(cfg)
    seconds["7_task_b"] = round(time.perf_counter() - t0, 1)
    t0 = time.perf_counter()
    print(f"[demo] 8_positive_control ({cfg.control.env}, buffer_init vs scratch) ...", flush=True)
    control = _positive_control(cfg)
    seconds["8_positive_control"] = round(time.perf_counter() - t0, 1)
    summary = _summary(cfg, report, control, seconds)
    print((cfg.out / "report" / "results.md").read_text())
    print(
        json.dumps({k: summary[k] for k in ("threshold", "steps_to_threshold", "speedup", "speedup_means")})
    )
    print("[demo] hand, Pose B:", summary["angle_comparison"]["in_words"], flush=True)
    print(f"[demo] positive control, {cfg.control.env}:", control["in_words"], flush=True)
    return summary


@draccus.wrap()
def _main(cfg: DemoConfig) -> None:
    logging.basicConfig(level=logging.WARNING)
    demo(cfg)


def main() -> None:
    run_cli(_main)


if __name__ == "__main__":
    main()
