#!/usr/bin/env python
"""Object transfer (paper Fig. 6, Question 3): T-pipe with the buffer initialised from the 3-prong's replay data,
and the football from 3-prong + T-pipe data (other objects: their frozen rewards are kept), each against
learning from scratch, several seeds.

    python scripts/reproduce_object_transfer.py --seeds='[0,1,2]' --steps=8000          # CPU, state-based
    python scripts/reproduce_object_transfer.py --scale.pixels=true --scale.device=cuda # GPU, pixels + VICE

Writes <output_dir>/{t_pipe,football}/{curves.png,results.md,results.json}.
"""

from dataclasses import dataclass, field
from pathlib import Path

import draccus

import reboot_lerobot  # noqa: F401
from reboot_lerobot.rl.experiments import Arm, SimScale, replay_of, run_arm, sim_train_config, write_report
from reboot_lerobot.rl.train_config import PriorSourceConfig


@dataclass
class ObjectTransferConfig:
    output_dir: str = "outputs/reproduce/object_transfer"
    scale: SimScale = field(default_factory=SimScale)
    prior_steps: int = 8000
    steps: int = 8000
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    threshold: float = 0.3


@draccus.wrap()
def main(cfg: ObjectTransferConfig) -> None:
    out = Path(cfg.output_dir)
    root = out / "runs"
    s = cfg.scale
    run_arm(Arm("three_prong", lambda seed, o: sim_train_config(s, "three_prong_pose_a", o, seed, cfg.prior_steps)),
            [0], root)
    valve = PriorSourceConfig(root=replay_of(root, "three_prong"), reward="frozen")
    t_pipe_arms = [
        Arm("t_pipe_buffer_init", lambda seed, o: sim_train_config(s, "t_pipe", o, seed, cfg.steps, prior=[valve])),
        Arm("t_pipe_scratch", lambda seed, o: sim_train_config(s, "t_pipe", o, seed, cfg.steps)),
    ]
    t_pipe = {a.name: run_arm(a, cfg.seeds, root) for a in t_pipe_arms}
    write_report(t_pipe, out / "t_pipe", cfg.threshold, "Object transfer: 3-prong -> T-pipe",
                 [("t_pipe_buffer_init", "t_pipe_scratch")], cfg.steps)
    pipe = PriorSourceConfig(root=replay_of(root, "t_pipe_buffer_init"), reward="frozen")
    football_arms = [
        Arm("football_buffer_init", lambda seed, o: sim_train_config(s, "football", o, seed, cfg.steps,
                                                                     prior=[valve, pipe])),
        Arm("football_scratch", lambda seed, o: sim_train_config(s, "football", o, seed, cfg.steps)),
    ]
    football = {a.name: run_arm(a, cfg.seeds, root) for a in football_arms}
    write_report(football, out / "football", cfg.threshold, "Object transfer: 3-prong + T-pipe -> football",
                 [("football_buffer_init", "football_scratch")], cfg.steps)
    for name in ("t_pipe", "football"):
        print((out / name / "results.md").read_text())


if __name__ == "__main__":
    main()
