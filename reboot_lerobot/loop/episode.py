"""One in-hand episode on a LeRobot robot (the sim twin or the real hand), at the robot's control rate.

The episode runner is the only place where robot observations become dataset frames and policy batches, so the
online buffer, the replay dataset and the policy all see exactly the same numbers.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from lerobot.utils.robot_utils import precise_sleep

from reboot_lerobot.hand.drop_detection import PALM_CAMERA, PalmDropDetector
from reboot_lerobot.hand.features import CAMERAS, JOINT_KEYS, WRIST_KEYS, action_dict, state_vector
from reboot_lerobot.tasks import goal_angle_deg, is_success

STATE_KEY = "observation.state"
ENV_STATE_KEY = "observation.environment_state"


def image_key(camera: str) -> str:
    return f"observation.images.{camera}"


@dataclass
class Episode:
    """Frames o_0..o_T (T+1 of them) and the T transitions between them."""

    frames: list[dict[str, np.ndarray]] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)  # filled by the loop's reward source when it is recorded
    terminated: list[bool] = field(default_factory=list)
    truncated: list[bool] = field(default_factory=list)
    success: list[bool] = field(default_factory=list)  # ground truth of o_{t+1}, where known
    dropped: bool = False
    final_angle_deg: float = float("nan")  # ground-truth goal angle after the last step (sim); nan on the real hand

    @property
    def num_steps(self) -> int:
        return len(self.actions)

    @property
    def final_success(self) -> bool:
        return bool(self.success and self.success[-1])

    @property
    def any_success(self) -> bool:
        return any(self.success)


def robot_frame(robot, obs: dict, cameras: tuple[str, ...] = CAMERAS, privileged: bool = False) -> dict:
    """Dataset-keyed frame (images HWC uint8, as LeRobot datasets take them) from a robot observation."""
    frame: dict[str, np.ndarray] = {STATE_KEY: state_vector(obs)}
    for cam in cameras:
        if cam in obs:
            frame[image_key(cam)] = np.ascontiguousarray(obs[cam], dtype=np.uint8)
    if privileged:
        sim = getattr(robot, "simulator", None)
        if sim is None:
            raise ValueError("privileged object state was asked for, but the robot has no simulator; "
                             "set policy.use_object_state=false on the real hand")
        frame[ENV_STATE_KEY] = np.asarray(sim.object_state(), dtype=np.float32)
    return frame


def frames_to_batch(frames: list[dict[str, np.ndarray]], device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
    """Stack frames into a policy batch: images become uint8 (N, 3, H, W), vectors float32 (N, D)."""
    batch: dict[str, torch.Tensor] = {}
    for key in frames[0]:
        arr = np.stack([f[key] for f in frames])
        if key.startswith("observation.images."):
            batch[key] = torch.from_numpy(arr).permute(0, 3, 1, 2).contiguous().to(device)
        else:
            batch[key] = torch.from_numpy(arr.astype(np.float32)).to(device)
    return batch


class GroundTruth:
    """Success and drops read from the simulator; absent on the real hand, where VICE is the only judge."""

    def __init__(self, robot, task: str):
        self.sim = getattr(robot, "simulator", None)
        self.task = task

    @property
    def available(self) -> bool:
        return self.sim is not None

    def success(self) -> bool:
        if self.sim is None:
            return False
        return bool(is_success(self.task, self.sim.object_pose()[1]))

    def angle_deg(self) -> float:
        return float(goal_angle_deg(self.task, self.sim.object_pose()[1])) if self.sim is not None else float("nan")

    def dropped(self) -> bool:
        return bool(self.sim.object_dropped()) if self.sim is not None else False


def run_in_hand_episode(
    robot,
    act: Callable[[dict[str, np.ndarray]], np.ndarray],
    task: str,
    max_steps: int,
    wrist_hold: np.ndarray,
    cameras: tuple[str, ...] = CAMERAS,
    privileged: bool = False,
    fps: float | None = None,
    drop_detector: PalmDropDetector | None = None,
) -> Episode:
    """Run the in-hand policy from the current (reset) state until a drop or the time limit.

    `act(frame) -> (16,)` joint targets. The wrist holds `wrist_hold` (the in-hand
    phase controls the fingers only). `fps` paces the loop on the real robot; None runs as fast as possible (sim).
    A drop is what the simulator reports; on the real hand, what `drop_detector` sees through the palm camera.
    """
    truth = GroundTruth(robot, task)
    if not truth.available and drop_detector is None:
        raise ValueError("the real hand needs a drop_detector (a PalmDropDetector from reboot-calibrate-drop) to "
                         "end an episode when the object falls")
    if drop_detector is not None:
        drop_detector.reset()
    episode = Episode()
    frame = robot_frame(robot, robot.get_observation(), cameras, privileged)
    episode.frames.append(frame)
    wrist = np.asarray(wrist_hold, dtype=np.float64)
    for t in range(max_steps):
        start = time.perf_counter()
        joints = np.asarray(act(frame), dtype=np.float64).reshape(-1)
        if joints.shape[0] != len(JOINT_KEYS) or not np.all(np.isfinite(joints)):
            raise ValueError(f"in-hand policy returned {joints.shape[0]} values or non-finite targets; "
                             f"it must return {len(JOINT_KEYS)} finite joint targets")
        sent = robot.send_action(action_dict(np.concatenate([joints, wrist])))
        applied = np.array([sent.get(k, v) for k, v in zip(JOINT_KEYS, joints, strict=True)], dtype=np.float32)
        if fps is not None:
            precise_sleep(max(0.0, 1.0 / fps - (time.perf_counter() - start)))
        obs = robot.get_observation()
        frame = robot_frame(robot, obs, cameras, privileged)
        dropped = truth.dropped() if truth.available else drop_detector.dropped(obs[PALM_CAMERA])
        episode.frames.append(frame)
        episode.actions.append(applied)
        episode.success.append(truth.success())
        episode.terminated.append(dropped)
        episode.truncated.append(not dropped and t == max_steps - 1)
        if dropped:
            episode.dropped = True
            break
    episode.final_angle_deg = truth.angle_deg()
    return episode


def wrist_position(obs: dict) -> np.ndarray:
    return np.array([obs[k] for k in WRIST_KEYS], dtype=np.float64)
