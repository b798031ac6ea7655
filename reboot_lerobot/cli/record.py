"""`reboot-record`: record reset demonstrations (the SpaceMouse, or in sim the scripted pick-up expert).

    reboot-record --robot.type=reboot_hand_sim --robot.object=three_prong --robot.image_size=64 \
        --dataset.root=outputs/reset_demos                    # scripted expert, 160 demos (the paper's count)
    reboot-record --robot.type=reboot_hand_sim --robot.object=t_pipe --first_object=false ...   # 30 demos
    reboot-record --robot.type=reboot_hand --teleop.type=reboot_spacemouse --dataset.root=...      # real hand

All objects go into one reset-demo dataset (task string = object), which is what the multi-object reset policy
trains on; `reboot-train-reset` selects one object's episodes for the single-object policy.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import draccus
import numpy as np
from lerobot.robots import RobotConfig
from lerobot.teleoperators.config import TeleoperatorConfig

import reboot_lerobot.hand  # noqa: F401  (registers reboot_hand / reboot_hand_sim)
import reboot_lerobot.teleop  # noqa: F401  (registers spacemouse)
from reboot_lerobot.checks import check_fields, check_robot_fields
from reboot_lerobot.cli.entry import run_cli
from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig

if TYPE_CHECKING:
    from reboot_lerobot.reset.recorder import RecordStats

logger = logging.getLogger(__name__)


@dataclass
class DemoDatasetConfig:
    root: Path = Path("outputs/reset_demos")
    repo_id: str = "local/reboot_reset_demos"
    storage: str = "image"  # "image" (PNG in parquet, fast CPU reads) or "video"
    include_env_state: bool = False  # sim only: also store the privileged object state


@dataclass
class RecordResetConfig:
    robot: RobotConfig = field(default_factory=lambda: RebootHandSimConfig(start="table", image_size=64))
    # None = the scripted pick-up expert (sim only); e.g. --teleop.type=reboot_spacemouse for a person.
    teleop: TeleoperatorConfig | None = None
    dataset: DemoDatasetConfig = field(default_factory=DemoDatasetConfig)
    # Task string of the demos; None = the sim robot's object. The real hand needs it (the object in use).
    object: str | None = None
    # None = the paper's counts: 160 for the first object, 30 for each new one.
    num_episodes: int | None = None
    first_object: bool = True
    max_steps: int = 120  # 12 s at 10 Hz
    fps: int = 10
    reset_time_s: float = 5.0  # real hand: pause for the operator to put the object back on the table
    expert_noise_xy: float = 0.004  # sim expert: grasp-point jitter (m), so demos are not all identical
    seed: int = 0

    def __post_init__(self) -> None:
        # Every number at parse time, before the robot connects or the dataset is created.
        check_fields(self, num_episodes=">=1?", max_steps=">=1", fps=">=1", reset_time_s=">=0",
                     expert_noise_xy=">=0", seed=">=0")
        check_robot_fields(self.robot)


def run(cfg: RecordResetConfig) -> RecordStats:
    from reboot_lerobot.data.writer_lock import acquire
    from reboot_lerobot.reset.recorder import default_num_demos

    sim = cfg.robot.type == "reboot_hand_sim"
    if cfg.teleop is None and not sim:
        raise ValueError("the scripted expert runs only in sim: use --robot.type=reboot_hand_sim, or record "
                         "the real hand with --teleop.type=reboot_spacemouse")
    task = cfg.object or getattr(cfg.robot, "object", None)
    if not task:
        raise ValueError(
            "--object is required on the real hand (the object being picked up, e.g. three_prong)"
        )
    if sim and getattr(cfg.robot, "start", "table") != "table":
        cfg.robot.start = "table"  # reset demos start with the object on the table
    n = cfg.num_episodes or default_num_demos(cfg.first_object)
    image_size = int(getattr(cfg.robot, "image_size", 128))

    # a second writer is refused before anything connects
    with acquire(cfg.dataset.root, flag="--dataset.root"):
        stats = _record(cfg, sim, task, n, image_size)
    rate = stats.saved / max(1, stats.saved + stats.discarded)
    print(f"saved {stats.saved} {task} demos to {cfg.dataset.root} ({stats.discarded} discarded, "
          f"{stats.timeouts} timed out, success {rate:.0%}, {stats.seconds:.1f} s)")
    return stats


def _record(cfg: RecordResetConfig, sim: bool, task: str, n: int, image_size: int) -> RecordStats:
    from lerobot.robots.utils import make_robot_from_config
    from lerobot.teleoperators.utils import make_teleoperator_from_config

    from reboot_lerobot.data.schemas import reset_demo_features
    from reboot_lerobot.data.writer import EpisodeWriter
    from reboot_lerobot.reset.recorder import ExpertSource, SpaceMouseSource, record_demos
    from reboot_lerobot.seeding import continued_seed
    from reboot_lerobot.teleop.scripted_expert import ExpertParams, ScriptedPickupExpert

    robot = make_robot_from_config(cfg.robot)
    teleop = make_teleoperator_from_config(cfg.teleop) if cfg.teleop is not None else None
    robot.connect()
    try:
        features = reset_demo_features(image_size=image_size, storage=cfg.dataset.storage,
                                       include_env_state=cfg.dataset.include_env_state)
        writer = EpisodeWriter(cfg.dataset.root, cfg.dataset.repo_id, features, fps=cfg.fps,
                               robot_type=robot.name, reboot_meta={"kind": "reset_demos"})
        # A re-run appends to the demos on disk: its draws continue from them instead of starting over at
        # `seed` (which would record the same demos again); a new dataset draws exactly what it always did.
        done = writer.num_episodes
        placement = (
            np.random.default_rng(continued_seed(cfg.seed, done, "record-placement")) if done else None
        )
        if teleop is not None:
            teleop.connect()
            source = SpaceMouseSource(teleop)
        else:
            expert_seed = continued_seed(cfg.seed, done, "record-expert")
            source = ExpertSource(
                ScriptedPickupExpert(ExpertParams(noise_xy=cfg.expert_noise_xy), seed=expert_seed)
            )

        def prepare(r) -> None:
            if sim:
                r.reset("table", rng=placement)
            else:
                logger.info("put the %s on the table; recording starts in %.0f s", task, cfg.reset_time_s)
                time.sleep(cfg.reset_time_s)

        try:
            return record_demos(robot, source, writer, task, n, max_steps=cfg.max_steps,
                                fps=None if sim else cfg.fps, prepare_episode=prepare)
        finally:
            writer.close()
    finally:
        if teleop is not None and teleop.is_connected:
            teleop.disconnect()
        robot.disconnect()


def main() -> None:
    logging.basicConfig(level=logging.INFO)
    run_cli(lambda: run(draccus.parse(RecordResetConfig)))


if __name__ == "__main__":
    main()
