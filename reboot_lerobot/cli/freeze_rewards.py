"""`reboot-freeze-rewards --root=outputs/train/pose_a/replay --checkpoint=outputs/train/pose_a/vice`.

Writes the classifier's rewards into the replay dataset's `next.reward` with provenance (checkpoint id, sha256
of its content, time) in meta/reboot.json and the card; `stats.json` is updated. A dataset frozen before needs
`--refreeze=true`.
"""

import json
import logging
from dataclasses import dataclass

import draccus

import reboot_lerobot  # noqa: F401  (headless GL defaults before anything imports mujoco)
from reboot_lerobot.checks import check_fields
from reboot_lerobot.cli.entry import run_cli


@dataclass
class FreezeConfig:
    root: str  # the replay dataset folder
    checkpoint: str  # VICE checkpoint folder (config.json + model.safetensors) or Hub repo id
    refreeze: bool = False  # replace rewards frozen before (with another classifier)
    batch_size: int = 256
    workers: int = 2  # PNG decoding threads

    def __post_init__(self) -> None:
        check_fields(self, batch_size=">=1", workers=">=1")


@draccus.wrap()
def freeze(cfg: FreezeConfig) -> None:
    from reboot_lerobot.data.freeze import freeze_rewards
    from reboot_lerobot.rewards import load_reward_fn

    reward_fn, provenance = load_reward_fn(cfg.checkpoint)
    record = freeze_rewards(cfg.root, reward_fn, provenance, refreeze=cfg.refreeze, batch_size=cfg.batch_size,
                            workers=cfg.workers)
    print(json.dumps({k: v for k, v in record.items() if k != "previous"}))


def main() -> None:
    logging.basicConfig(level=logging.INFO)
    run_cli(freeze)


if __name__ == "__main__":
    main()
