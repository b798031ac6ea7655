#!/usr/bin/env python
"""Positive control of buffer initialisation: a prior that must help, the replay of a run on the *same* task.

    python scripts/reproduce_positive_control.py                          # CPU, state + ground truth, ~2 h on 2 cores
    python scripts/reproduce_positive_control.py --source_steps=30000 --steps=20000 --seeds='[0,1,2,3]'
    # the same arms in float32 eager on an earlier run's source (the in-hand learning check of the numerics)
    python scripts/reproduce_positive_control.py --source_replay=outputs/reproduce/positive_control/runs/source/seed100/replay \
      --scale.policy.compile=false --scale.policy.bf16_matmul=false --seeds='[0]' \
      --output_dir=outputs/reproduce/positive_control_float32

Stage 1 trains the source: `task` from scratch (seed `source_seed`, `source_steps`), whose replay dataset ends with
its rewards frozen. Stage 2 trains `buffer_init` (the source's replay loaded as `reward: frozen` into the prior
buffer, 50/50 batches) and `scratch` on the same task for every seed; the scratch runs start beside the source.
If buffer initialisation with this prior does not reach the thresholds clearly sooner (the issue asks for >= 2x),
the prior-data path is broken and no transfer figure means anything. Writes <output_dir>/report/ (success rate) and
<output_dir>/report_angle/ (mean final goal angle), each with curves.png, results.md and results.json; the source's
own last evaluation is in <output_dir>/source.json. `--source_replay` skips stage 1 and uses an earlier source's
replay dataset (its run folder's eval.csv, when there, describes it in source.json).
"""

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import draccus

import reboot_lerobot  # noqa: F401
from reboot_lerobot.learner.metrics import read_eval_csv
from reboot_lerobot.loop.config import PriorSourceConfig
from reboot_lerobot.loop.experiments import (
    Arm,
    SimScale,
    grid,
    replay_of,
    run_arms,
    sim_train_config,
    write_success_and_angle_reports,
)
from reboot_lerobot.tasks import TASKS


def _default_scale() -> SimScale:
    return SimScale(eval_every=1000, eval_episodes=20,  # jobs 0: the measured schedule
                    policy=replace(SimScale().policy, compile=True, bf16_matmul=True))


@dataclass
class PositiveControlConfig:
    output_dir: str = "outputs/reproduce/positive_control"
    task: str = "three_prong_pose_b"
    scale: SimScale = field(default_factory=_default_scale)
    source_steps: int = 20_000  # the same-task run whose replay is the prior
    source_seed: int = 100  # not one of `seeds`: the prior comes from another run than the ones it helps
    steps: int = 15_000  # budget of each compared run
    prior_transitions: int | None = None  # None: all of the source's replay
    source_replay: str | None = None  # an earlier source's replay dataset (a path every Ray node reads): no stage 1
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    threshold: float = 0.3  # success rate
    angle_threshold: float = 25.0  # mean final goal angle (deg); random joint targets leave ~35 deg

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"task={self.task!r}: choose one of {TASKS}")
        if self.source_replay is not None and not (Path(self.source_replay) / "meta" / "info.json").exists():
            raise ValueError(f"source_replay={self.source_replay!r} is not a LeRobot dataset (no meta/info.json): "
                             f"pass a finished source run's replay folder")
        if self.source_seed in self.seeds:
            raise ValueError(f"source_seed={self.source_seed} is also in seeds; pick a seed of its own")


@draccus.wrap()
def main(cfg: PositiveControlConfig) -> None:
    out = Path(cfg.output_dir)
    root = out / "runs"
    s = cfg.scale
    source = Arm("source", lambda seed, o: sim_train_config(s, cfg.task, o, seed, cfg.source_steps))
    scratch = Arm("scratch", lambda seed, o: sim_train_config(s, cfg.task, o, seed, cfg.steps))
    source_replay = Path(cfg.source_replay or replay_of(root, "source", cfg.source_seed))
    prior = [PriorSourceConfig(root=str(source_replay), reward="frozen", num_transitions=cfg.prior_transitions)]
    buffer_init = Arm("buffer_init", lambda seed, o: sim_train_config(s, cfg.task, o, seed, cfg.steps, prior=prior),
                      after=None if cfg.source_replay else "source")
    runs = grid([scratch, buffer_init], cfg.seeds)
    if cfg.source_replay is None:
        runs.insert(0, (source, cfg.source_seed))
    results = run_arms(runs, root, jobs=s.jobs, ray_address=s.ray_address)
    source_csv = source_replay.parent / "eval.csv"
    source_rows = read_eval_csv(source_csv) if source_csv.exists() else []
    summary = {"task": cfg.task, "source_replay": str(source_replay), "source_seed": cfg.source_seed,
               "source_steps": cfg.source_steps,
               "source_last_eval": source_rows[-1] if source_rows else None,
               "source_best_success": max((r["success_rate"] for r in source_rows), default=None)}
    out.mkdir(parents=True, exist_ok=True)
    (out / "source.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary), flush=True)
    results = {name: results[name] for name in ("buffer_init", "scratch")}
    reports = write_success_and_angle_reports(
        results, out / "report", f"Positive control: {cfg.task} with its own earlier replay as the prior",
        [("buffer_init", "scratch")], cfg.steps, cfg.threshold, cfg.angle_threshold)
    print({metric: r["speedups"] for metric, r in reports.items()})


if __name__ == "__main__":
    main()
