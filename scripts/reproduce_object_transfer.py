#!/usr/bin/env python
"""Object transfer (paper Fig. 6, Question 3): T-pipe with the buffer initialised from the 3-prong's replay
data, and the football from 3-prong + T-pipe data (other objects: their frozen rewards are kept), each against
learning from scratch, several seeds.

    python scripts/reproduce_object_transfer.py --seeds='[0,1,2]' --steps=8000          # CPU, state-based
    python scripts/reproduce_object_transfer.py --scale.pixels=true \
        --scale.policy.device=cuda  # GPU, pixels + VICE

The 3-prong run goes first, the T-pipe arms once it has finished, the football arms once the T-pipe
buffer-init runs have (their replay is part of the football's prior); `--scale.jobs` runs at a time;
`--objects='[t_pipe]'` leaves the football out. Writes
<output_dir>/{t_pipe,football}/ (success rate) and <output_dir>/{t_pipe,football}_angle/ (mean final goal
angle), each with curves.png, results.md and results.json.
"""

from dataclasses import dataclass, field
from pathlib import Path

import draccus

import reboot_lerobot  # noqa: F401
from reboot_lerobot.loop.config import PriorSourceConfig
from reboot_lerobot.loop.harness import Arm, grid, replay_of, run_arms
from reboot_lerobot.loop.report import write_success_and_angle_reports
from reboot_lerobot.loop.scales import ExperimentScale, sim_train_config


@dataclass
class ObjectTransferConfig:
    output_dir: str = "outputs/reproduce/object_transfer"
    scale: ExperimentScale = field(default_factory=ExperimentScale)
    prior_steps: int = 8000
    steps: int = 8000
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    # the objects learned with and without the prior: '[t_pipe]' leaves out the football (whose prior is the
    # T-pipe buffer-init runs' replay, so it needs t_pipe)
    objects: list[str] = field(default_factory=lambda: ["t_pipe", "football"])
    threshold: float = 0.3  # success rate
    # Mean final goal angle (deg). With the object left where it starts the angle averages about 90 (T-pipe,
    # no symmetry) and 45 (football, 180 deg symmetry).
    t_pipe_angle_threshold: float = 60.0
    football_angle_threshold: float = 30.0

    def __post_init__(self) -> None:
        if self.objects not in (["t_pipe"], ["t_pipe", "football"]):
            raise ValueError(
                f"objects={self.objects}: choose '[t_pipe]' or '[t_pipe,football]' (the football's "
                f"prior includes the T-pipe buffer-init runs' replay)"
            )


@draccus.wrap()
def main(cfg: ObjectTransferConfig) -> None:
    out = Path(cfg.output_dir)
    root = out / "runs"
    s = cfg.scale
    three_prong = Arm("three_prong", lambda seed, o: sim_train_config(s, "three_prong_pose_a", o, seed,
                                                                      cfg.prior_steps))
    valve = PriorSourceConfig(root=replay_of(root, "three_prong"), reward="frozen")
    pipe = PriorSourceConfig(root=replay_of(root, "t_pipe_buffer_init"), reward="frozen")
    arms = [
        Arm(
            "t_pipe_buffer_init",
            lambda seed, o: sim_train_config(s, "t_pipe", o, seed, cfg.steps, prior=[valve]),
            after="three_prong",
        ),
        Arm("t_pipe_scratch", lambda seed, o: sim_train_config(s, "t_pipe", o, seed, cfg.steps)),
        Arm(
            "football_buffer_init",
            lambda seed, o: sim_train_config(s, "football", o, seed, cfg.steps, prior=[valve, pipe]),
            after="t_pipe_buffer_init",
        ),
        Arm("football_scratch", lambda seed, o: sim_train_config(s, "football", o, seed, cfg.steps)),
    ]
    arms = [arm for arm in arms if any(arm.name.startswith(f"{name}_") for name in cfg.objects)]
    results = run_arms(
        [(three_prong, 0), *grid(arms, cfg.seeds)], root, jobs=s.jobs, ray_address=s.ray_address
    )
    for name, title, angle in (("t_pipe", "Object transfer: 3-prong -> T-pipe", cfg.t_pipe_angle_threshold),
                               ("football", "Object transfer: 3-prong + T-pipe -> football",
                                cfg.football_angle_threshold)):
        if name not in cfg.objects:
            continue
        pair = (f"{name}_buffer_init", f"{name}_scratch")
        write_success_and_angle_reports({k: results[k] for k in pair}, out / name, title, [pair], cfg.steps,
                                        cfg.threshold, angle)


if __name__ == "__main__":
    main()
