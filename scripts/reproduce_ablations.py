#!/usr/bin/env python
"""Ablations (paper appendix), all on 3-prong Pose B, several seeds:

- initial buffer size: the prior subsampled uniformly from Pose A's data at two sizes (paper: 30k vs 60k of
  168k; here `small_fraction` and `large_fraction` of Pose A's run);
- prior from another object (T-pipe, frozen rewards) vs the same object (Pose A, relabelled);
- fine-tuning Pose A's actor and critics (no buffer initialisation) vs buffer initialisation;
- and learning from scratch, for reference.

    python scripts/reproduce_ablations.py --seeds='[0,1,2]' --steps=8000

The two prior runs (Pose A, T-pipe) go first; every arm starts once the run it reuses has finished,
`--scale.jobs` runs at a time. Writes <output_dir>/report/ (success rate) and <output_dir>/report_angle/ (mean
final goal angle), each with curves.png, results.md and results.json.
"""

from dataclasses import dataclass, field
from pathlib import Path

import draccus

import reboot_lerobot  # noqa: F401
from reboot_lerobot.loop.config import PriorSourceConfig
from reboot_lerobot.loop.harness import Arm, grid, policy_of, replay_of, run_arms
from reboot_lerobot.loop.report import write_success_and_angle_reports
from reboot_lerobot.loop.scales import ExperimentScale, sim_train_config

TASK = "three_prong_pose_b"


@dataclass
class AblationConfig:
    output_dir: str = "outputs/reproduce/ablations"
    scale: ExperimentScale = field(default_factory=ExperimentScale)
    prior_steps: int = 8000
    steps: int = 8000
    small_fraction: float = 30 / 168  # the paper's 30k of Pose A's 168k transitions
    large_fraction: float = 60 / 168  # ... and 60k
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    threshold: float = 0.3  # success rate
    angle_threshold: float = 25.0  # mean final goal angle (deg); Pose B's evaluation starts average about 35


@draccus.wrap()
def main(cfg: AblationConfig) -> None:
    out = Path(cfg.output_dir)
    root = out / "runs"
    s = cfg.scale
    pose_a = Arm(
        "pose_a", lambda seed, o: sim_train_config(s, "three_prong_pose_a", o, seed, cfg.prior_steps)
    )
    t_pipe = Arm("t_pipe", lambda seed, o: sim_train_config(s, "t_pipe", o, seed, cfg.prior_steps))
    n_small, n_large = (max(1, int(f * cfg.prior_steps)) for f in (cfg.small_fraction, cfg.large_fraction))

    def same_object(n: int | None) -> list[PriorSourceConfig]:
        return [PriorSourceConfig(root=replay_of(root, "pose_a"), reward="relabel", num_transitions=n)]

    other_object = [
        PriorSourceConfig(root=replay_of(root, "t_pipe"), reward="frozen", num_transitions=n_large)
    ]
    arms = [
        Arm(
            "prior_large",
            lambda seed, o: sim_train_config(s, TASK, o, seed, cfg.steps, prior=same_object(n_large)),
            after="pose_a",
        ),
        Arm(
            "prior_small",
            lambda seed, o: sim_train_config(s, TASK, o, seed, cfg.steps, prior=same_object(n_small)),
            after="pose_a",
        ),
        Arm(
            "prior_other_object",
            lambda seed, o: sim_train_config(s, TASK, o, seed, cfg.steps, prior=other_object),
            after="t_pipe",
        ),
        Arm(
            "fine_tune_pose_a",
            lambda seed, o: sim_train_config(
                s, TASK, o, seed, cfg.steps, fine_tune_from=policy_of(root, "pose_a")
            ),
            after="pose_a",
        ),
        Arm("scratch", lambda seed, o: sim_train_config(s, TASK, o, seed, cfg.steps)),
    ]
    results = run_arms(
        [(pose_a, 0), (t_pipe, 0), *grid(arms, cfg.seeds)], root, jobs=s.jobs, ray_address=s.ray_address
    )
    results = {a.name: results[a.name] for a in arms}
    comparisons = [("prior_large", "prior_small"), ("prior_large", "prior_other_object"),
                   ("prior_large", "fine_tune_pose_a"), ("prior_large", "scratch")]
    title = f"Ablations on {TASK} (buffer size, prior object, fine-tuning)"
    write_success_and_angle_reports(results, out / "report", title, comparisons, cfg.steps, cfg.threshold,
                                    cfg.angle_threshold)


if __name__ == "__main__":
    main()
