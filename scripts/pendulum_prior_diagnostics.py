#!/usr/bin/env python
"""What limits the Pendulum positive control: does the prior carry the behaviour (90 % of every batch from
it), and does the update count bound learning (UTD 4 for both arms instead of 2)? Three seeds per arm, the
same settings as the positive control (hidden 64, batch 128, 300 random steps, 2500 steps, 3 evaluation
episodes).

    python scripts/reproduce_sim_reposition.py --env=Pendulum-v1 ... \
        --output_dir=outputs/reproduce/pendulum_positive_control
    python scripts/pendulum_prior_diagnostics.py \
        --prior=outputs/reproduce/pendulum_positive_control/runs/prior/seed100/replay \
        --output_dir=outputs/diag/pendulum

Each run's evaluation curve is printed as one line; finished runs (done.json) are skipped when rerun.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    from lerobot_policy_rlpd import RLPDConfig

    from reboot_lerobot.learner.gym_train import GymTrainConfig, train_gym
    from reboot_lerobot.learner.machine_tuning import tune_for_training
    from reboot_lerobot.learner.prior_config import PriorSourceConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--prior", required=True, help="the positive control's prior replay dataset")
    ap.add_argument("--output_dir", type=Path, default=Path("outputs/diag/pendulum"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = ap.parse_args(argv)
    prior = [PriorSourceConfig(root=args.prior, reward="frozen")]
    base = dict(
        env="Pendulum-v1",
        steps=2500,
        start_steps=300,
        eval_every=250,
        eval_episodes=3,
        torch_threads=1,
        progress=False,
    )

    def policy(utd_ratio: int) -> RLPDConfig:
        return RLPDConfig(utd_ratio=utd_ratio, batch_size=128, actor_hidden_dims=[64, 64],
                          critic_hidden_dims=[64, 64], init_temperature=None)

    arms = {"frac0.9_utd2": dict(policy=policy(2), prior=prior, prior_fraction=0.9),
            "buffer_init_utd4": dict(policy=policy(4), prior=prior), "scratch_utd4": dict(policy=policy(4))}
    for seed in args.seeds:
        for name, kw in arms.items():
            out = args.output_dir / name / f"seed{seed}"
            if (out / "done.json").exists():
                continue
            t0 = time.perf_counter()
            run = GymTrainConfig(**base, **kw, seed=seed, output_dir=out)
            tune_for_training(run.torch_threads, run.policy.device, run.policy.compile)
            rows = train_gym(run, log=lambda _: None)
            (out / "done.json").write_text(json.dumps({"wall_s": time.perf_counter() - t0}))
            print(name, seed, [(int(r["step"]), round(r["eval_return_mean"])) for r in rows], flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
