#!/usr/bin/env python
"""Learning check for the fast numerics (issue 16, item 3): does RLPD with `torch.compile` + bfloat16 matmuls learn a
standard Gymnasium task as float32 eager does? Same seeds, same settings, two arms, through the experiment harness.

    python scripts/check_numerics.py [--seeds='[0,1,2]'] [--steps=2500] [--output_dir=outputs/check_numerics]

Writes <output_dir>/report/{curves.png,results.md,results.json}: evaluation return vs environment steps per arm and
the steps each seed needed to reach `threshold`; "learns as float32 does" means within the seed spread.
"""

from dataclasses import dataclass, field
from pathlib import Path

import draccus
from lerobot_policy_rlpd import RLPDConfig

import reboot_lerobot  # noqa: F401
from reboot_lerobot.learner.gym_train import GymTrainConfig
from reboot_lerobot.loop.experiments import Arm, grid, run_arms, write_report


@dataclass
class NumericsCheckConfig:
    output_dir: str = "outputs/check_numerics"
    env: str = "Pendulum-v1"
    steps: int = 2500
    start_steps: int = 300
    eval_every: int = 250
    eval_episodes: int = 3
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    threshold: float = -400.0  # Pendulum: random about -1200, learned above -200
    jobs: int = 1


def _gym_config(cfg: NumericsCheckConfig, seed: int, out: Path, fast: bool) -> GymTrainConfig:
    policy = RLPDConfig(push_to_hub=False, utd_ratio=2, batch_size=128, actor_hidden_dims=[64, 64],
                        critic_hidden_dims=[64, 64], compile=fast, bf16_matmul=fast)
    return GymTrainConfig(env=cfg.env, steps=cfg.steps, start_steps=cfg.start_steps, eval_every=cfg.eval_every,
                          eval_episodes=cfg.eval_episodes, seed=seed, output_dir=out, policy=policy, progress=False)


@draccus.wrap()
def main(cfg: NumericsCheckConfig) -> None:
    out = Path(cfg.output_dir)
    arms = [Arm("float32_eager", lambda seed, o: _gym_config(cfg, seed, o, fast=False)),
            Arm("compiled_bf16", lambda seed, o: _gym_config(cfg, seed, o, fast=True))]
    results = run_arms(grid(arms, cfg.seeds), out / "runs", jobs=cfg.jobs)
    report = write_report(results, out / "report", cfg.threshold, f"{cfg.env}: compiled bf16 vs float32 eager",
                          [("compiled_bf16", "float32_eager")], cfg.steps, metric="eval_return")
    print((out / "report" / "results.md").read_text())
    print(report["speedups"])


if __name__ == "__main__":
    main()
