"""`reboot-train`: the autonomous REBOOT loop (Algorithm 1) on `reboot_hand_sim` or `reboot_hand`.

    reboot-train --task=three_prong_pose_b --output_dir=outputs/train/pose_b \
        --reward.type=vice --reward.goal_root=outputs/goals/three_prong_pose_b \
        --reset.mode=policy --reset.multi_object_policy=outputs/reset/multi/pretrained_model \
        --prior='[{root: outputs/train/pose_a/replay, reward: relabel, num_transitions: 60000}]'

Resume a killed run with the same command plus `--resume=true`.
"""


import json
import logging

import draccus

import reboot_lerobot  # noqa: F401  (headless GL defaults before mujoco)
import reboot_lerobot.hand  # noqa: F401  (registers reboot_hand / reboot_hand_sim)
from reboot_lerobot.cli.entry import run_cli
from reboot_lerobot.learner.machine_tuning import tune_for_training
from reboot_lerobot.loop.autonomous import train
from reboot_lerobot.loop.config import RebootTrainConfig
from reboot_lerobot.loop.policy_setup import policy_compiles


@draccus.wrap()
def _main(cfg: RebootTrainConfig) -> None:
    tune_for_training(cfg.torch_threads, cfg.policy.device, policy_compiles(cfg))
    rows = train(cfg)
    if rows:
        print(json.dumps({"final": rows[-1], "output_dir": cfg.output_dir}))


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    run_cli(_main)


if __name__ == "__main__":
    main()
