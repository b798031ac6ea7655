"""`reboot-collect-goals --robot.type=reboot_hand_sim --robot.object=t_pipe --task=t_pipe \
    --root=outputs/goals/t_pipe`.

The paper's goal-image procedure through the robot interface: the same command runs on `reboot_hand` (a person
places the object and presses Enter each round) and on `reboot_hand_sim` (the simulator places it).
"""

import json
import logging
from dataclasses import dataclass, field

import draccus
from lerobot.robots import RobotConfig

import reboot_lerobot  # noqa: F401  (headless GL defaults before mujoco)
from reboot_lerobot.checks import check_fields, check_robot_fields
from reboot_lerobot.cli.entry import run_cli
from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig  # noqa: F401  (registers reboot_hand / reboot_hand_sim)


@dataclass
class CollectGoalsConfig:
    robot: RobotConfig = field(default_factory=lambda: RebootHandSimConfig())
    task: str = "three_prong_pose_a"  # one of reboot_lerobot.tasks.TASKS
    root: str | None = None  # default: outputs/goals/<task>
    repo_id: str | None = None  # default: local/reboot_goals_<task>
    num_frames: int = 400
    frames_per_round: int = 25
    close_s: float = 1.0
    random_s: float = 1.5
    fps: int = 10
    random_scale: float = 1.0  # rad around the grasp: goal postures spread as a policy's do (data/goals.py)
    # sim only: keep the frames within this goal angle (deg), rounds until num_frames are kept (data/goals.py)
    max_goal_angle_deg: float | None = None
    placement_shift_m: float = 0.0  # sim only: put the object down up to this far toward the wrist (m)
    storage: str = "image"  # image (PNG in parquet) or video (AV1 mp4)
    seed: int = 0
    push_to_hub: bool = False

    def __post_init__(self) -> None:
        # Every number at parse time, before the robot connects or the dataset is created.
        check_fields(self, num_frames=">=1", frames_per_round=">=1", close_s=">=0", random_s=">=0", fps=">=1",
                     random_scale=">=0", seed=">=0", max_goal_angle_deg=">0?",
                     placement_shift_m=">=0")
        check_robot_fields(self.robot)


@draccus.wrap()
def collect(cfg: CollectGoalsConfig) -> None:
    import numpy as np
    from lerobot.robots.utils import make_robot_from_config

    from reboot_lerobot.data.goals import GoalProcedure, collect_goals, goal_writer
    from reboot_lerobot.data.writer_lock import acquire
    from reboot_lerobot.seeding import continued_seed
    from reboot_lerobot.tasks import TASK_OBJECT, TASKS

    if cfg.task not in TASKS:
        raise ValueError(f"--task={cfg.task!r} is unknown; use one of {TASKS}")
    obj = getattr(cfg.robot, "object", None)
    if obj is not None and obj != TASK_OBJECT[cfg.task]:
        raise ValueError(f"--robot.object={obj} but task {cfg.task} is for the {TASK_OBJECT[cfg.task]}; pass "
                         f"--robot.object={TASK_OBJECT[cfg.task]}")
    proc = GoalProcedure(
        num_frames=cfg.num_frames,
        frames_per_round=cfg.frames_per_round,
        close_s=cfg.close_s,
        random_s=cfg.random_s,
        fps=cfg.fps,
        random_scale=cfg.random_scale,
        max_goal_angle_deg=cfg.max_goal_angle_deg,
        placement_shift_m=cfg.placement_shift_m,
    )
    root = cfg.root or f"outputs/goals/{cfg.task}"
    repo_id = cfg.repo_id or f"local/reboot_goals_{cfg.task}"
    with acquire(root, flag="--root"):  # a second writer is refused before the robot connects
        robot = make_robot_from_config(cfg.robot)
        robot.connect()
        try:
            sim = getattr(robot, "simulator", None) is not None
            writer = goal_writer(root, repo_id, cfg.task, cfg.robot.image_size, sim, cfg.storage, proc,
                                 robot_type=robot.name, source=f"{cfg.robot.type} via reboot-collect-goals")
            # A re-run appends rounds: their draws go on from the rounds on disk rather than repeat them.
            seed = continued_seed(cfg.seed, writer.num_episodes, "collect-goals")
            with writer:
                n = collect_goals(robot, cfg.task, writer, proc, rng=np.random.default_rng(seed))
        finally:
            robot.disconnect()
    if cfg.push_to_hub:
        from reboot_lerobot.data.hub import push_dataset

        push_dataset(root, None if repo_id.startswith("local/") else repo_id)
    print(json.dumps({"root": root, "repo_id": repo_id, "frames": n, "rounds": writer.num_episodes}))


def main() -> None:
    logging.basicConfig(level=logging.INFO)
    run_cli(collect)


if __name__ == "__main__":
    main()
