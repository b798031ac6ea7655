"""The in-hand actor: what the robot side of the loop does in one episode, shared by the local trainer and the
remote actor process so that both derive image size, pacing, the wrist hold, drops and evaluation in one
place.

`Act` is the hook for what chooses the joint targets: by default the RLPD policy (uniform random during the
warm-up, a sample while exploring, the mode when evaluating); a scripted controller can be passed instead.
The actor reads the run's configuration only through `ActingSettings`, the few fields an episode needs, taken
once from it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from lerobot_policy_rlpd import RLPDPolicy

from reboot_lerobot.hand.constants import CONTROL_HZ, WRIST_READY
from reboot_lerobot.hand.drop_detection import PALM_CAMERA, PalmDropDetector
from reboot_lerobot.hand.features import CAMERAS
from reboot_lerobot.loop.config import RebootTrainConfig
from reboot_lerobot.loop.episode import Episode, frames_to_batch, run_in_hand_episode, wrist_position

# act(frame, explore, warm_up) -> 16 joint targets
Act = Callable[[dict[str, np.ndarray], bool, bool], np.ndarray]


def robot_image_size(cfg: RebootTrainConfig) -> int:
    """Side of the robot's square camera frames (both robot configs have `image_size`)."""
    return int(getattr(cfg.robot, "image_size", 128))


def load_drop_detector(cfg: RebootTrainConfig) -> PalmDropDetector | None:
    """The real hand's palm-camera drop detector (checked before the robot connects); None in sim."""
    if cfg.is_sim or cfg.drop_reference is None:
        return None
    return PalmDropDetector.load(cfg.drop_reference)


def policy_act(policy: RLPDPolicy, device: str, rng: np.random.Generator, generator: torch.Generator) -> Act:
    """The RLPD policy as an `Act`: uniform random joint targets during the warm-up, a policy sample while
    exploring, the deterministic mode for evaluation."""

    def act(frame: dict[str, np.ndarray], explore: bool, warm_up: bool) -> np.ndarray:
        # uniform over the policy's action range (joint targets, or offsets under relative control)
        if warm_up:
            return rng.uniform(policy.config.action_low, policy.config.action_high)
        batch = frames_to_batch([{k: frame[k] for k in policy.config.input_features}], device)
        out = policy.sample_action(batch, generator) if explore else _mode(policy, batch)
        return out[0].cpu().numpy()

    return act


def _mode(policy: RLPDPolicy, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    was_training = policy.training
    policy.eval()
    try:
        return policy.select_action(batch)
    finally:
        policy.train(was_training)


@dataclass(frozen=True)
class ActingSettings:
    """What an in-hand episode reads from the run's configuration (`from_config`)."""

    task: str
    episode_steps: int
    start_steps: int  # training episodes act uniformly at random while the run has fewer env steps
    is_sim: bool  # privileged state recorded, the wrist held at WRIST_READY
    realtime: bool  # paced at the robot's control rate
    policy_cameras: tuple[str, ...]  # the cameras the policy sees; none for a state policy
    joint_step_rad: float | None  # relative control: actions are joint offsets of at most this

    @classmethod
    def from_config(cls, cfg: RebootTrainConfig) -> ActingSettings:
        """The settings of `cfg`; `realtime` unset paces the real hand and lets the simulator run free."""
        lc = cfg.learner
        return cls(
            task=cfg.task,
            episode_steps=cfg.episode_steps,
            start_steps=cfg.start_steps,
            is_sim=cfg.is_sim,
            realtime=cfg.realtime if cfg.realtime is not None else not cfg.is_sim,
            policy_cameras=tuple(lc.cameras) if lc.use_images else (),
            joint_step_rad=lc.joint_step_rad,
        )


class InHandActor:
    """Runs in-hand episodes on `robot` with `act`; `episode(explore, env_steps)` warms up while `env_steps`
    is below `settings.start_steps` (training episodes only)."""

    def __init__(self, settings: ActingSettings, robot, act: Act, drop_detector: PalmDropDetector | None):
        self.settings = settings
        self.robot = robot
        self.act = act
        self.drop_detector = drop_detector
        # pace at the robot's rate; sim steps as fast as it can
        self.fps = float(CONTROL_HZ) if settings.realtime else None
        self.wrist_hold = np.array(WRIST_READY) if settings.is_sim else None

    def _wrist_hold(self) -> np.ndarray:
        if self.wrist_hold is not None:
            return self.wrist_hold
        return wrist_position(self.robot.get_observation())  # the real arm holds where the reset left it

    def episode(self, explore: bool, env_steps: int) -> Episode:
        s = self.settings
        warm_up = explore and env_steps < s.start_steps
        cameras = CAMERAS if explore else self.eval_cameras()
        narrow = getattr(self.robot, "cameras_rendered", None)
        with narrow(cameras) if narrow is not None and cameras != CAMERAS else contextlib.nullcontext():
            return run_in_hand_episode(
                self.robot, lambda f: self.act(f, explore, warm_up), s.task, s.episode_steps,
                self._wrist_hold(), cameras=cameras, privileged=s.is_sim, fps=self.fps,
                drop_detector=self.drop_detector, joint_step=s.joint_step_rad,
            )

    def eval_cameras(self) -> tuple[str, ...]:
        """What an evaluation episode reads from the cameras: the policy's, if it sees images (an evaluation
        is scored by the simulator and never stored), and the palm camera where it detects drops (the real
        hand). The simulated twin renders nothing else, which is most of a state policy's evaluation time."""
        needed = set(self.settings.policy_cameras)
        if self.drop_detector is not None:
            needed.add(PALM_CAMERA)
        return tuple(c for c in CAMERAS if c in needed)
