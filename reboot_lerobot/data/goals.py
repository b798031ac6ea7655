"""Goal-image collection, the paper's appendix procedure, through LeRobot's ``Robot`` interface.

Per round: the object is placed in the palm in the task's goal pose (sim: the simulator puts it there, the
pose taken from ``reboot_lerobot.tasks``; real hand: a person does and presses Enter), the fingers close for
``close_s`` (1 s), then random finger actions run for ``random_s`` (1.5 s); every control step's observation
is kept, 25 per round at 10 Hz, until ``num_frames`` (400). One round = one episode of the task's goal
dataset. The paper does not give the random actions' size; ``random_scale`` (1 rad around the grasp, clamped
to the joint ranges by the robot) is sized so that the goal images' finger postures come close to the spread
of a policy's. On the real hand that is no wider than the loop's own warm-up, whose random joint targets span
each joint's whole range every step; watch the object, and lower ``random_scale`` if it leaves the goal pose
during the random phase.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reboot_lerobot.checks import check_fields, require
from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.writer import EpisodeWriter
from reboot_lerobot.hand.features import ACTION_KEYS, CAMERAS, NUM_JOINTS, WRIST_KEYS, state_vector
from reboot_lerobot.progress import progress_bar

log = logging.getLogger(__name__)

# A gentle grasp around an object lying in the palm (rad, FINGER_JOINTS order): fingers curled, thumb opposed.
DEFAULT_CLOSE = [0.0, 0.55, 0.55, 0.35] * 3 + [0.55, 0.1, 0.45, 0.35]

GOAL_POSE_TEXT: dict[str, str] = {
    "three_prong_pose_a": "3-prong object in the palm with one leg pointing straight at the wall (+x), "
                          "within 5 degrees",
    "three_prong_pose_b": "3-prong object in the palm with one leg pointing straight at the robot (-x), "
                          "within 5 degrees",
    "t_pipe": "T-pipe in the palm with its stem pointing straight at the robot (-x), within 5 degrees",
    "football": "football in the palm with its long axis along the wall-robot axis (x), within 5 degrees",
}


@dataclass
class GoalProcedure:
    """The appendix numbers; ``frames_per_round`` must equal (close_s + random_s) * fps."""

    num_frames: int = 400
    frames_per_round: int = 25
    close_s: float = 1.0
    random_s: float = 1.5
    fps: int = 10
    # rad, uniform noise of the random finger actions around the closed posture. Wide on purpose: the goal
    # set's hand postures must overlap the replay's, or the classifier tells goal from replay by the fingers
    # and its reward ignores the object (measured: 0.15 rad gave a rank correlation with the goal angle of
    # -0.20, 1.0 gave 0.51; docs/results/vice_vs_ground_truth).
    random_scale: float = 1.0
    # deg, sim only: keep only the frames whose object is within this goal angle (the simulator's ground
    # truth) and run rounds until num_frames are kept. The random finger actions turn the object: on Pose A at
    # 1.0 rad only 40-46 % of the frames stayed within 5 deg (median 5.5-7 deg, 90th percentile 15-18 deg), so
    # goal images labelled orientations that fail the task as goals (docs/results/vice_tracks_success). None:
    # keep every frame (the real hand: nothing measures the object's pose, a person discards a round whose
    # object moved).
    max_goal_angle_deg: float | None = None
    # m, sim only: each round's object is put down up to this far from the simulator's rest point toward the
    # wrist (uniform), where a policy's objects slide; 0: at the rest point (+-8 mm), as the in-hand start
    # does
    placement_shift_m: float = 0.0
    # rounds allowed per round needed (num_rounds) before a filtered collection gives up
    max_rounds_factor: int = 10
    close_joints: list[float] = field(default_factory=lambda: list(DEFAULT_CLOSE))

    def __post_init__(self) -> None:
        check_fields(self, num_frames=">=1", frames_per_round=">=1", close_s=">=0", random_s=">=0", fps=">=1",
                     random_scale=">=0", max_goal_angle_deg=">0?", max_rounds_factor=">=1",
                     placement_shift_m=">=0")
        steps = self.close_steps + self.random_steps
        if steps != self.frames_per_round:
            raise ValueError(
                f"frames_per_round={self.frames_per_round} but close_s + random_s at fps={self.fps} "
                f"gives {steps} control steps per round; one frame is kept per step, so set "
                f"frames_per_round={steps} or change close_s/random_s"
            )
        if self.num_frames <= 0:
            raise ValueError(f"num_frames={self.num_frames} must be positive (the paper uses 400)")
        require(all(math.isfinite(float(q)) for q in self.close_joints), "close_joints", self.close_joints,
                "16 finite joint targets (rad)")
        if len(self.close_joints) != NUM_JOINTS:
            raise ValueError(
                f"close_joints has {len(self.close_joints)} values; the hand has {NUM_JOINTS} joints"
            )

    @property
    def close_steps(self) -> int:
        return int(round(self.close_s * self.fps))

    @property
    def random_steps(self) -> int:
        return int(round(self.random_s * self.fps))

    @property
    def num_rounds(self) -> int:
        return math.ceil(self.num_frames / self.frames_per_round)


def goal_quat(task: str, resolution_deg: float = 0.5) -> np.ndarray:
    """A palm-resting orientation (yaw only) that meets the task's success definition best."""
    from reboot_lerobot.tasks import goal_angle_deg

    yaws = np.deg2rad(np.arange(0.0, 360.0, resolution_deg))
    quats = np.stack([np.cos(yaws / 2), np.zeros_like(yaws), np.zeros_like(yaws), np.sin(yaws / 2)], axis=1)
    angles = [goal_angle_deg(task, q) for q in quats]
    return quats[int(np.argmin(angles))]


def is_sim_robot(robot) -> bool:
    return getattr(robot, "simulator", None) is not None


def open_hand(robot, steps: int = 5) -> None:
    """Open the fingers (all joint targets 0) and hold the wrist, so the object can be put in the palm."""
    obs = robot.get_observation()
    action = {k: 0.0 for k in ACTION_KEYS[:NUM_JOINTS]} | {k: float(obs[k]) for k in WRIST_KEYS}
    for _ in range(steps):
        robot.send_action(action)


def place_in_goal_pose(robot, task: str, prompt: Callable[[str], str] = input,
                       rng: np.random.Generator | None = None, jitter_deg: float = 2.0,
                       shift_m: float = 0.0) -> None:
    """Put the object in the palm in the goal pose: the simulator does it (`shift_m`: up to that far toward
    the wrist), or a person (hand opened first)."""
    if is_sim_robot(robot):
        q = goal_quat(task)
        rng = rng or np.random.default_rng()
        jitter = math.radians(jitter_deg)  # the goal, give or take a person's placement error
        yaw = 2.0 * math.atan2(q[3], q[0]) + rng.uniform(-jitter, jitter)
        if shift_m > 0:  # draws only when asked: the default procedure's draws are unchanged
            robot.reset("palm", yaw=yaw, rng=rng, x_offset=-float(rng.uniform(0.0, shift_m)))
        else:
            robot.reset("palm", yaw=yaw, rng=rng)
        return
    open_hand(robot)
    prompt(
        f"Place the object in the palm: {GOAL_POSE_TEXT.get(task, task)}. Press Enter when it rests there. "
    )


def collect_goals(robot, task: str, writer: EpisodeWriter, procedure: GoalProcedure | None = None,
                  rng: np.random.Generator | None = None, prompt: Callable[[str], str] = input,
                  realtime: bool | None = None) -> int:
    """Run the procedure on a connected robot, writing one episode per round; returns frames written."""
    proc = procedure or GoalProcedure()
    rng = rng or np.random.default_rng(0)
    sim = is_sim_robot(robot)
    filtered = proc.max_goal_angle_deg is not None
    if proc.placement_shift_m > 0 and not sim:
        raise ValueError(
            f"placement_shift_m={proc.placement_shift_m} is for the simulator's placement; on the "
            "real hand a person puts the object down (leave it 0)"
        )
    if filtered and not sim:
        raise ValueError(
            f"max_goal_angle_deg={proc.max_goal_angle_deg} needs the simulator's object pose; on the "
            "real hand leave it None and discard a round whose object left the goal pose"
        )
    realtime = (not sim) if realtime is None else realtime
    close = np.asarray(proc.close_joints, dtype=np.float64)
    written = 0
    max_rounds = proc.num_rounds * (proc.max_rounds_factor if filtered else 1)
    with progress_bar(total=proc.num_frames, desc=f"goal images {task}", unit="frame") as bar:
        for rnd in range(max_rounds):
            if written >= proc.num_frames:
                break
            place_in_goal_pose(robot, task, prompt, rng, shift_m=proc.placement_shift_m)
            obs = robot.get_observation()
            wrist = np.array([obs[k] for k in WRIST_KEYS])
            n = proc.frames_per_round if filtered else min(proc.frames_per_round, proc.num_frames - written)
            kept = 0
            for step in range(n):
                t0 = time.perf_counter()
                if step < proc.close_steps:
                    joints = close
                else:
                    joints = close + rng.uniform(-proc.random_scale, proc.random_scale, size=NUM_JOINTS)
                action = np.concatenate([joints, wrist])
                sent = robot.send_action(dict(zip(ACTION_KEYS, map(float, action))))
                obs = robot.get_observation()
                angle = None
                if sim and (filtered or S.GOAL_ANGLE in writer.features):
                    from reboot_lerobot.tasks import goal_angle_deg

                    angle = goal_angle_deg(task, robot.simulator.object_pose()[1])
                if filtered and (angle > proc.max_goal_angle_deg or written + kept >= proc.num_frames):
                    continue  # the object left the goal pose (or the set is full): the round goes on unkept
                frame = {
                    S.STATE: state_vector(obs),
                    S.ACTION: np.array([sent.get(k, a) for k, a in zip(ACTION_KEYS, action)], np.float32),
                    S.GOAL_ROUND: np.array([rnd], np.int64),
                    "task": task,
                }
                for cam in CAMERAS:
                    if S.image_key(cam) in writer.features:
                        frame[S.image_key(cam)] = obs[cam]
                if S.ENV_STATE in writer.features:
                    frame[S.ENV_STATE] = robot.simulator.object_state().astype(np.float32)
                if S.GOAL_ANGLE in writer.features:
                    frame[S.GOAL_ANGLE] = np.array([angle], np.float32)
                writer.add_frame(frame)
                kept += 1
                bar.update(1)
                if realtime:
                    time.sleep(max(0.0, 1.0 / proc.fps - (time.perf_counter() - t0)))
            if kept:
                writer.save_episode()
            written += kept
    if written < proc.num_frames:
        log.warning(
            "goal images: %d of %d frames kept within %s deg after %d rounds",
            written,
            proc.num_frames,
            proc.max_goal_angle_deg,
            max_rounds,
        )
    return written


def goal_writer(root: str | Path, repo_id: str, task: str, image_size: int, sim: bool, storage: S.Storage,
                procedure: GoalProcedure, robot_type: str, source: str) -> EpisodeWriter:
    """The goal dataset's writer with the card context (task, object, goal pose, procedure)."""
    from reboot_lerobot.tasks import TASK_OBJECT

    meta = {
        "kind": "goal_images",
        "task": task,
        "object": TASK_OBJECT.get(task),
        "goal_pose": GOAL_POSE_TEXT.get(task, task),
        "close_s": procedure.close_s,
        "random_s": procedure.random_s,
        "random_scale": procedure.random_scale,
        "max_goal_angle_deg": procedure.max_goal_angle_deg,
        "placement_shift_m": procedure.placement_shift_m,
        "frames_per_round": procedure.frames_per_round,
        "placement": "by the simulator (goal pose from reboot_lerobot.tasks)" if sim else "by a person",
        "source": source,
    }
    feats = S.goal_features(image_size=image_size, storage=storage, include_env_state=sim)
    return EpisodeWriter(root, repo_id, feats, fps=procedure.fps, robot_type=robot_type, reboot_meta=meta)
