#!/usr/bin/env python
"""Task transfer (paper Fig. 5a, Question 2): 3-prong Pose B with the buffer initialised from Pose A's replay
data (same object: relabelled by the live reward) vs Pose B from scratch, several seeds.

    python scripts/reproduce_task_transfer.py --seeds='[0,1,2]' --steps=8000            # CPU, state-based
    python scripts/reproduce_task_transfer.py --scale.pixels=true --scale.device=cuda   # GPU, pixels + VICE

The Pose A run (seed 0) goes first; the Pose B scratch runs fill the other workers meanwhile (`--scale.jobs`), and
the buffer-init runs start once Pose A has finished. Writes one report per threshold:
<output_dir>/report/ (the paper's success rate) and <output_dir>/report_angle/ (mean final goal angle, degrees),
each with curves.png, results.md and results.json.
"""

from dataclasses import dataclass, field
from pathlib import Path

import draccus

import reboot_lerobot  # noqa: F401
from reboot_lerobot.rl.experiments import (
    Arm,
    SimScale,
    grid,
    replay_of,
    run_arms,
    sim_train_config,
    write_report,
)
from reboot_lerobot.rl.train_config import PriorSourceConfig


@dataclass
class TaskTransferConfig:
    output_dir: str = "outputs/reproduce/task_transfer"
    scale: SimScale = field(default_factory=SimScale)
    prior_steps: int = 8000  # Pose A run that provides the prior data
    steps: int = 8000  # budget of each Pose B run
    prior_transitions: int | None = None  # None: all of Pose A's data (the paper: 60k of 168k)
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    threshold: float = 0.3  # success rate
    # Mean final goal angle (deg) of the evaluation episodes: progress below the 5 deg success line. Random joint
    # targets leave Pose B's evaluation starts at about 35 deg.
    angle_threshold: float = 25.0


@draccus.wrap()
def main(cfg: TaskTransferConfig) -> None:
    out = Path(cfg.output_dir)
    root = out / "runs"
    s = cfg.scale
    pose_a = Arm("pose_a", lambda seed, o: sim_train_config(s, "three_prong_pose_a", o, seed, cfg.prior_steps))
    prior = [PriorSourceConfig(root=replay_of(root, "pose_a"), reward="relabel", num_transitions=cfg.prior_transitions)]
    buffer_init = Arm("buffer_init", lambda seed, o: sim_train_config(s, "three_prong_pose_b", o, seed, cfg.steps,
                                                                      prior=prior), after="pose_a")
    scratch = Arm("scratch", lambda seed, o: sim_train_config(s, "three_prong_pose_b", o, seed, cfg.steps))
    # Pose A first, a scratch run beside it, then every seed of both Pose B arms (order of submission)
    first = cfg.seeds[0]
    runs = [(pose_a, 0), (scratch, first), (buffer_init, first), *grid([buffer_init, scratch], cfg.seeds[1:])]
    results = run_arms(runs, root, jobs=s.jobs)
    results = {name: results[name] for name in ("buffer_init", "scratch")}
    for folder, metric, threshold in (("report", "success_rate", cfg.threshold),
                                      ("report_angle", "final_angle_deg", cfg.angle_threshold)):
        report = write_report(results, out / folder, threshold, "Task transfer: 3-prong Pose A -> Pose B",
                              [("buffer_init", "scratch")], cfg.steps, metric=metric)
        print((out / folder / "results.md").read_text())
        print(report["speedups"])


if __name__ == "__main__":
    main()
