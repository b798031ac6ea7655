#!/usr/bin/env python
"""Positive control of buffer initialisation: a prior that must help, the replay of a run on the *same* task.

    python scripts/reproduce_positive_control.py                  # CPU, state + ground truth, ~2 h on 2 cores
    python scripts/reproduce_positive_control.py --source_steps=30000 --steps=20000 --seeds='[0,1,2,3]'
    # the same arms in float32 eager on an earlier run's source (the in-hand learning check of the numerics)
    python scripts/reproduce_positive_control.py \
      --source_replay=outputs/reproduce/positive_control/runs/source/seed100/replay \
      --scale.policy.compile=false --scale.policy.bf16_matmul=false --seeds='[0]' --arms='[buffer_init]' \
      --output_dir=outputs/reproduce/positive_control_float32

Stage 1 trains the source: `task` from scratch (seed `source_seed`, `source_steps`), whose replay dataset ends
with its rewards frozen. Stage 2 trains `buffer_init` (the source's replay loaded as `reward: frozen` into the
prior buffer, 50/50 batches) and `scratch` on the same task for every seed; the scratch runs start beside the
source. If buffer initialisation with this prior does not reach the thresholds clearly sooner (the issue asks
for >= 2x), the prior-data path is broken and no transfer figure means anything. Writes <output_dir>/report/
(success rate) and <output_dir>/report_angle/ (mean final goal angle), each with curves.png, results.md and
results.json; the source's own last evaluation is in <output_dir>/source.json. `--source_replay` skips stage 1
and uses an earlier source's replay dataset (its run folder's eval.csv, when there, describes it in
source.json).

`--source=scripted` replaces stage 1 by `source_steps` transitions of the scripted rotation expert on `task`
(a finger gait that turns the valve and holds once a leg is within 5 deg; noisy actions), a prior that reaches
the goal in many episodes without any learning; its arm is `buffer_init_scripted`, its reports
report_scripted/ and report_scripted_angle/, and in the same output folder it reuses the learned variant's
finished scratch runs:

    python scripts/reproduce_positive_control.py --source=scripted  # after the command above: 3 runs, ~35 min
"""

import json
from dataclasses import dataclass, field
from pathlib import Path

import draccus

import reboot_lerobot  # noqa: F401
from reboot_lerobot.learner.metrics import read_eval_csv
from reboot_lerobot.loop.config import PriorSourceConfig
from reboot_lerobot.loop.harness import Arm, grid, replay_of, run_arms
from reboot_lerobot.loop.report import write_success_and_angle_reports
from reboot_lerobot.loop.scales import ExperimentScale, sim_train_config
from reboot_lerobot.loop.scripted_prior import replay_stats, scripted_prior_replay
from reboot_lerobot.tasks import TASKS


@dataclass
class PositiveControlConfig:
    output_dir: str = "outputs/reproduce/positive_control"
    task: str = "three_prong_pose_b"
    scale: ExperimentScale = field(default_factory=ExperimentScale)
    source_steps: int = 20_000  # the same-task run whose replay is the prior
    source_seed: int = 100  # not one of `seeds`: the prior comes from another run than the ones it helps
    steps: int = 15_000  # budget of each compared run
    prior_transitions: int | None = None  # None: all of the source's replay
    # an earlier source's replay dataset (a path every Ray node reads): no stage 1
    source_replay: str | None = None
    # learned: an RLPD run from scratch on `task` (stage 1); scripted: the scripted rotation expert's episodes
    # on `task` (`sim.scripted.ScriptedRotate`, noisy actions), a prior that reaches the goal without learning
    source: str = "learned"
    source_noise: float = 0.1  # scripted: Gaussian action noise, as a fraction of each joint's half-range
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    # the compared arms to train: e.g. '[buffer_init]' to rerun one arm in other settings (its report has that
    # arm)
    arms: list[str] = field(default_factory=lambda: ["scratch", "buffer_init"])
    threshold: float = 0.3  # success rate
    angle_threshold: float = 25.0  # mean final goal angle (deg); random joint targets leave ~35 deg

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"task={self.task!r}: choose one of {TASKS}")
        if self.source not in ("learned", "scripted"):
            raise ValueError(f"source={self.source!r}: choose learned (an RLPD run on the task) or scripted "
                             f"(the scripted rotation expert's episodes)")
        if self.source == "scripted" and self.source_replay is not None:
            raise ValueError("source_replay reuses a learned source; leave it out with source=scripted")
        if self.source_replay is not None and not (Path(self.source_replay) / "meta" / "info.json").exists():
            raise ValueError(
                f"source_replay={self.source_replay!r} is not a LeRobot dataset (no meta/info.json): "
                f"pass a finished source run's replay folder"
            )
        if not self.arms or not set(self.arms) <= {"scratch", "buffer_init"}:
            raise ValueError(f"arms={self.arms}: choose from scratch and buffer_init")
        if self.source_seed in self.seeds:
            raise ValueError(f"source_seed={self.source_seed} is also in seeds; pick a seed of its own")


@draccus.wrap()
def main(cfg: PositiveControlConfig) -> None:
    out = Path(cfg.output_dir)
    root = out / "runs"
    s = cfg.scale
    scratch = Arm("scratch", lambda seed, o: sim_train_config(s, cfg.task, o, seed, cfg.steps))
    runs, suffix, ours, after = [], "", "buffer_init", None
    if cfg.source == "scripted":  # recorded here, before any run: no learning, a few minutes
        source_replay = Path(
            scripted_prior_replay(
                s,
                cfg.task,
                root / "source_scripted" / f"seed{cfg.source_seed}",
                cfg.source_steps,
                cfg.source_noise,
                root / "rotation_gait.json",
                seed=cfg.source_seed,
            )
        )
        suffix, ours = "_scripted", "buffer_init_scripted"
    elif cfg.source_replay is not None:
        source_replay = Path(cfg.source_replay)
    else:
        source = Arm("source", lambda seed, o: sim_train_config(s, cfg.task, o, seed, cfg.source_steps))
        runs.append((source, cfg.source_seed))
        source_replay, after = Path(replay_of(root, "source", cfg.source_seed)), "source"
    prior = [
        PriorSourceConfig(root=str(source_replay), reward="frozen", num_transitions=cfg.prior_transitions)
    ]
    buffer_init = Arm(ours, lambda seed, o: sim_train_config(s, cfg.task, o, seed, cfg.steps, prior=prior),
                      after=after)
    runs += grid(
        [arm for arm, name in ((scratch, "scratch"), (buffer_init, "buffer_init")) if name in cfg.arms],
        cfg.seeds,
    )
    results = run_arms(runs, root, jobs=s.jobs, ray_address=s.ray_address)
    source_csv = source_replay.parent / "eval.csv"
    source_rows = read_eval_csv(source_csv) if source_csv.exists() else []
    summary = {"task": cfg.task, "source": cfg.source, "source_replay": str(source_replay),
               "source_seed": cfg.source_seed, "source_steps": cfg.source_steps,
               "source_last_eval": source_rows[-1] if source_rows else None,
               "source_best_success": max((r["success_rate"] for r in source_rows), default=None),
               "source_replay_stats": replay_stats(source_replay)}
    out.mkdir(parents=True, exist_ok=True)
    (out / f"source{suffix}.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary), flush=True)
    results = {name: results[name] for name in (ours, "scratch") if name in results}
    what = "a scripted expert's episodes" if cfg.source == "scripted" else "its own earlier replay"
    reports = write_success_and_angle_reports(
        results, out / f"report{suffix}", f"Positive control: {cfg.task} with {what} as the prior",
        [(ours, "scratch")] if len(results) == 2 else [], cfg.steps, cfg.threshold, cfg.angle_threshold)
    print({metric: r["speedups"] for metric, r in reports.items()})


if __name__ == "__main__":
    main()
