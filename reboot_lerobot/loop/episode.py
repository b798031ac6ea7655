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

from reboot_lerobot.data.schemas import ENV_STATE, IMAGE_PREFIX, STATE, image_key
from reboot_lerobot.hand.constants import JOINT_LOWER, JOINT_UPPER
from reboot_lerobot.hand.drop_detection import PALM_CAMERA, PalmDropDetector
from reboot_lerobot.hand.features import CAMERAS, JOINT_KEYS, WRIST_KEYS, action_dict, state_vector
from reboot_lerobot.tasks import goal_angle_deg, is_success


@dataclass
class Episode:
    """Frames o_0..o_T (T+1 of them) and the T transitions between them."""

    frames: list[dict[str, np.ndarray]] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    # filled by the loop's reward source when it is recorded
    rewards: list[float] = field(default_factory=list)
    terminated: list[bool] = field(default_factory=list)
    truncated: list[bool] = field(default_factory=list)
    success: list[bool] = field(default_factory=list)  # ground truth of o_{t+1}, where known
    dropped: bool = False
    # ground-truth goal angle after the last step (sim); nan on the real hand
    final_angle_deg: float = float("nan")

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
    frame: dict[str, np.ndarray] = {STATE: state_vector(obs)}
    for cam in cameras:
        if cam in obs:
            frame[image_key(cam)] = np.ascontiguousarray(obs[cam], dtype=np.uint8)
    if privileged:
        sim = getattr(robot, "simulator", None)
        if sim is None:
            raise ValueError("privileged object state was asked for, but the robot has no simulator; "
                             "set policy.use_object_state=false on the real hand")
        frame[ENV_STATE] = np.asarray(sim.object_state(), dtype=np.float32)
    return frame


def frames_to_batch(frames: list[dict[str, np.ndarray]],
                    device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
    """Stack frames into a policy batch: images become uint8 (N, 3, H, W), vectors float32 (N, D)."""
    batch: dict[str, torch.Tensor] = {}
    for key in frames[0]:
        arr = np.stack([f[key] for f in frames])
        if key.startswith(IMAGE_PREFIX):
            batch[key] = torch.from_numpy(arr).permute(0, 3, 1, 2).contiguous().to(device)
        else:
            batch[key] = torch.from_numpy(arr.astype(np.float32)).to(device)
    return batch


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
    joint_step: float | None = None,
) -> Episode:
    """Run the in-hand policy from the current (reset) state until a drop or the time limit.

    `act(frame) -> (16,)` joint targets. The wrist holds `wrist_hold` (the in-hand
    phase controls the fingers only). `fps` paces the loop on the real robot; None runs as fast as possible
    (sim). A drop is what the simulator reports; on the real hand, what `drop_detector` sees through the palm
    camera. `joint_step` (rad): relative control, `act` returns offsets from the joints' present positions
    (each clipped to +-joint_step, the target to the joint limits); the episode stores the offsets the robot
    applied.
    """
    sim = getattr(robot, "simulator", None)  # the sim judges success and drops; the real hand has no judge
    if sim is None and drop_detector is None:
        raise ValueError(
            "the real hand needs a drop_detector (a PalmDropDetector from reboot-calibrate-drop) to "
            "end an episode when the object falls"
        )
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
        present = None
        if joint_step is not None:
            present = np.asarray(frame[STATE][:len(JOINT_KEYS)], dtype=np.float64)
            joints = np.clip(present + np.clip(joints, -joint_step, joint_step), JOINT_LOWER, JOINT_UPPER)
        sent = robot.send_action(action_dict(np.concatenate([joints, wrist])))
        applied = np.array(
            [sent.get(k, v) for k, v in zip(JOINT_KEYS, joints, strict=True)], dtype=np.float64
        )
        if present is not None:
            applied = np.clip(applied - present, -joint_step, joint_step)
        applied = applied.astype(np.float32)
        if fps is not None:
            precise_sleep(max(0.0, 1.0 / fps - (time.perf_counter() - start)))
        obs = robot.get_observation()
        frame = robot_frame(robot, obs, cameras, privileged)
        dropped = bool(sim.object_dropped()) if sim is not None else drop_detector.dropped(obs[PALM_CAMERA])
        episode.frames.append(frame)
        episode.actions.append(applied)
        episode.success.append(sim is not None and bool(is_success(task, sim.object_pose()[1])))
        episode.terminated.append(dropped)
        episode.truncated.append(not dropped and t == max_steps - 1)
        if dropped:
            episode.dropped = True
            break
    if sim is not None:  # the real hand has no ground-truth angle: it stays nan
        episode.final_angle_deg = float(goal_angle_deg(task, sim.object_pose()[1]))
    return episode


def wrist_position(obs: dict) -> np.ndarray:
    return np.array([obs[k] for k in WRIST_KEYS], dtype=np.float64)
