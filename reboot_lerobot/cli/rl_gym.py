"""`reboot-rl-gym --env=Pendulum-v1 --steps=5000`: RLPD from scratch on a Gymnasium task, one JSON line per
evaluation (`{"step": .., "eval_return_mean": ..}`), learning curve CSV + PNG and the policy
in --output_dir."""

import logging

import draccus

import reboot_lerobot  # noqa: F401  (headless GL defaults before any env imports mujoco)
from reboot_lerobot.cli.entry import run_cli
from reboot_lerobot.learner.gym_train import GymTrainConfig, train_gym
from reboot_lerobot.learner.machine_tuning import tune_for_training


@draccus.wrap()
def rl_gym(cfg: GymTrainConfig) -> None:
    from reboot_lerobot.data.writer_lock import acquire

    with acquire(cfg.output_dir, flag="--output_dir"):  # one writer per output folder
        tune_for_training(cfg.torch_threads, cfg.policy.device, cfg.policy.compile)
        train_gym(cfg)


def main() -> None:
    logging.basicConfig(level=logging.INFO)
    run_cli(rl_gym)


if __name__ == "__main__":
    main()
