#!/usr/bin/env python
"""Task transfer (paper Fig. 5a, Question 2): 3-prong Pose B with the buffer initialised from Pose A's replay
data (same object: relabelled by the live reward) vs Pose B from scratch, several seeds.

    python scripts/reproduce_task_transfer.py --seeds='[0,1,2]' --steps=8000            # CPU, state-based
    python scripts/reproduce_task_transfer.py --scale.pixels=true --scale.device=cuda   # GPU, pixels + VICE

Writes <output_dir>/report/{curves.png,results.md,results.json}.
"""

from dataclasses import dataclass, field
from pathlib import Path

import draccus

import reboot_lerobot  # noqa: F401
from reboot_lerobot.rl.experiments import Arm, SimScale, replay_of, run_arm, sim_train_config, write_report
from reboot_lerobot.rl.train_config import PriorSourceConfig


@dataclass
class TaskTransferConfig:
    output_dir: str = "outputs/reproduce/task_transfer"
    scale: SimScale = field(default_factory=SimScale)
    prior_steps: int = 8000  # Pose A run that provides the prior data
    steps: int = 8000  # budget of each Pose B run
    prior_transitions: int | None = None  # None: all of Pose A's data (the paper: 60k of 168k)
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    threshold: float = 0.3


@draccus.wrap()
def main(cfg: TaskTransferConfig) -> None:
    root = Path(cfg.output_dir) / "runs"
    s = cfg.scale
    run_arm(Arm("pose_a", lambda seed, out: sim_train_config(s, "three_prong_pose_a", out, seed, cfg.prior_steps)),
            [0], root)
    prior = [PriorSourceConfig(root=replay_of(root, "pose_a"), reward="relabel", num_transitions=cfg.prior_transitions)]
    arms = [Arm("buffer_init", lambda seed, out: sim_train_config(s, "three_prong_pose_b", out, seed, cfg.steps,
                                                                  prior=prior)),
            Arm("scratch", lambda seed, out: sim_train_config(s, "three_prong_pose_b", out, seed, cfg.steps))]
    results = {a.name: run_arm(a, cfg.seeds, root) for a in arms}
    report = write_report(results, Path(cfg.output_dir) / "report", cfg.threshold,
                          "Task transfer: 3-prong Pose A -> Pose B", [("buffer_init", "scratch")], cfg.steps)
    print((Path(cfg.output_dir) / "report" / "results.md").read_text())
    print(report["speedups"])


if __name__ == "__main__":
    main()
