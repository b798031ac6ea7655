"""The loop's reward: the live VICE classifier (the paper) or the simulator's ground truth (state-based CPU
runs).

Both answer the same questions, so the loop never branches on the reward type: what reward a new episode gets,
which rows the learner relabels and with what, what to do once per episode, what goes in a checkpoint, and how
the task's replay rewards are frozen at the end.
"""

from __future__ import annotations

import hashlib
import inspect
import logging
import math
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from reboot_lerobot.data import schemas as S
from reboot_lerobot.learner.relabel_cache import FrameRewardCache
from reboot_lerobot.loop.config import RebootTrainConfig, RewardConfig
from reboot_lerobot.loop.episode import Episode
from reboot_lerobot.seeding import restore_generator
from reboot_lerobot.tasks import (
    DROP_DISTANCE,
    DROP_PENALTY,
    SUCCESS_BONUS,
    SUCCESS_TOL_DEG,
    goal_angles_deg,
    ground_truth_reward,
)

logger = logging.getLogger(__name__)

# A drop is an absorbing failure state: the critic values it as paying, for ever, less per step than the worst
# reward a held object counts with (`RLPDConfig.reward_floor`, `absorbing_margin`; docs/training.md, "Drops").
# The ground truth's worst reward for an object still in the hand: -goal angle at 180 degrees (success only
# adds).
GROUND_TRUTH_HELD_FLOOR = -math.pi


class RewardSource(Protocol):
    """What the loop asks of a reward: the rewards of a new episode, the relabelling function the learner
    calls on sampled rows, a per-episode update, its checkpoint state, and the task's frozen rewards at the
    end."""

    source: S.RewardSource  # the provenance code written with each replay row
    relabel_online: bool  # whether online rows are relabelled at every update (VICE) or kept (ground truth)
    reward_floor: float | None  # the lowest reward of a held object; the learner values a drop below it
    required_keys: list[str]  # the observation keys the reward reads (kept in the buffers)

    @property
    def relabel_fn(self): ...

    def collect_rewards(self, episode: Episode) -> tuple[np.ndarray, S.RewardSource]: ...

    def update_per_episode(self, online, rng: np.random.Generator) -> dict[str, float]: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any] | None, ckpt: Path) -> None: ...

    def pretrained(self) -> dict[str, Any]: ...

    def freeze(self, replay_root: Path, ckpt: Path) -> None: ...


class GroundTruthReward:
    """The in-hand envs' reward from the stored object state: -angle + success bonus - drop penalty.

    State-based CPU experiments learn from it instead of VICE; relabelling a same-object prior row for a new
    task then means recomputing that task's reward from the row's object state, while other objects' rows keep
    theirs.

    A drop is read from the object's distance to the palm centre (fixed while the wrist holds the in-hand
    pose), so the reward needs nothing but the next observation and relabels prior rows of the same object.
    """

    source = S.RewardSource.ENV
    relabel_online = False  # stored ground truth is already this task's reward
    reward_floor = GROUND_TRUTH_HELD_FLOOR

    def __init__(self, task: str, palm_centre: np.ndarray):
        self.task = task
        self.palm_centre = np.asarray(palm_centre, dtype=np.float64)
        self.required_keys = [S.ENV_STATE]

    def __call__(self, next_obs: dict[str, np.ndarray]) -> np.ndarray:
        state = np.asarray(next_obs[S.ENV_STATE], dtype=np.float64)
        angle = np.radians(goal_angles_deg(self.task, state[:, 3:7]))
        dropped = np.linalg.norm(state[:, :3] - self.palm_centre, axis=1) > DROP_DISTANCE
        return ground_truth_reward(angle, dropped).astype(np.float32)

    @property
    def relabel_fn(self):
        return self

    def collect_rewards(self, episode: Episode) -> tuple[np.ndarray, S.RewardSource]:
        nxt = np.stack([f[S.ENV_STATE] for f in episode.frames[1:]])
        return self({S.ENV_STATE: nxt}), self.source

    def update_per_episode(self, online, rng) -> dict[str, float]:
        return {}

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any] | None, ckpt: Path) -> None:
        return None

    def pretrained(self) -> dict[str, Any]:
        return {}

    def freeze(self, replay_root: Path, ckpt: Path) -> None:
        """Freeze the ground truth as this task's rewards, with the reward definition's hash as provenance."""
        from reboot_lerobot.data.freeze import freeze_rewards

        code = "".join(
            inspect.getsource(f) for f in (GroundTruthReward.__call__, ground_truth_reward, goal_angles_deg)
        )
        digest = hashlib.sha256(
            f"{self.task}|{SUCCESS_BONUS}|{DROP_PENALTY}|{DROP_DISTANCE}|{SUCCESS_TOL_DEG}|{code}".encode())
        freeze_rewards(replay_root, self, checkpoint_id=f"sim-ground-truth/{self.task}",
                       content_hash=digest.hexdigest(), refreeze=True)


class ViceLoopReward:
    """VICE as in the paper: positives = goal images, negatives = online replay observations, one step per
    episode; reward log p(goal | o') relabels online and same-object prior rows at every RLPD update."""

    source = S.RewardSource.VICE_LIVE
    relabel_online = True

    def __init__(self, rc: RewardConfig, cameras: tuple[str, ...], image_size: int, seed: int, device: str):
        from lerobot_policy_vice import ViceConfig, ViceRewardModel

        from reboot_lerobot.rewards import ViceTrainer

        self.cfg = rc
        # the learner clips live, relabelled and frozen rewards up to it
        self.reward_floor = rc.vice_reward_floor
        if rc.vice_pretrained:
            from reboot_lerobot.data.readable import check_pretrained

            check_pretrained(
                rc.vice_pretrained, "retrain it with reboot-train-vice, or restore it from a copy"
            )
            policy = ViceRewardModel.from_pretrained(rc.vice_pretrained)
        else:
            policy = ViceRewardModel(ViceConfig(cameras=list(cameras), image_size=image_size, device=device,
                                                push_to_hub=False))
        self.trainer = ViceTrainer(policy, seed=seed, batch_size=rc.vice_batch_size)
        self.required_keys = list(self.trainer.image_keys)
        self.goals = load_goal_frames(rc, self.required_keys)
        logger.info("VICE: %d goal frames from %s", len(next(iter(self.goals.values()))),
                    rc.goal_root or rc.goal_repo_id)
        # Bumped by every classifier step and every load of weights: the relabel cache's scores are exact
        # until then.
        self.version = 0
        self._relabel = FrameRewardCache(self, lambda: self.version) if rc.vice_score_cache else self

    def __call__(self, next_obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.trainer.reward({k: next_obs[k] for k in self.required_keys})

    @property
    def relabel_fn(self):
        return self._relabel

    def collect_rewards(self, episode: Episode) -> tuple[np.ndarray, S.RewardSource]:
        nxt = {
            k: np.stack([f[k] for f in episode.frames[1:]]).transpose(0, 3, 1, 2) for k in self.required_keys
        }
        return self(nxt), self.source

    def update_per_episode(self, online, rng: np.random.Generator) -> dict[str, float]:
        info: dict[str, float] = {}
        n = self.cfg.vice_batch_size
        num_goals = len(next(iter(self.goals.values())))
        for _ in range(self.cfg.vice_updates_per_episode):
            idx = rng.integers(0, num_goals, size=n)
            goal = {k: torch.from_numpy(v[idx]) for k, v in self.goals.items()}
            replay = online.sample(n, rng)["next_observations"]
            info = self.trainer.update(goal, {k: replay[k] for k in self.required_keys})
            self.version += 1
        out = {f"vice/{k}": float(v) for k, v in info.items()}
        if isinstance(self._relabel, FrameRewardCache):
            out.update(self._relabel.stats())
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"optimizer": self.trainer.optimizer.state_dict(), "num_updates": self.trainer.num_updates,
                "generator": self.trainer.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any] | None, ckpt: Path) -> None:
        from lerobot_policy_vice import ViceRewardModel

        self.trainer.policy.load_state_dict(ViceRewardModel.from_pretrained(ckpt / "vice").state_dict())
        self.version += 1
        if state:
            self.trainer.optimizer.load_state_dict(state["optimizer"])
            self.trainer.num_updates = int(state["num_updates"])
            restore_generator(self.trainer.generator, state.get("generator"), "vice")

    def pretrained(self) -> dict[str, Any]:
        return {"vice": self.trainer.policy}

    def freeze(self, replay_root: Path, ckpt: Path) -> None:
        """Freeze this task's rewards with its final classifier (the checkpoint just written)."""
        from reboot_lerobot.data.freeze import freeze_rewards
        from reboot_lerobot.rewards import load_vice

        reward = load_vice(ckpt / "vice")
        prov = reward.provenance
        freeze_rewards(replay_root, reward, checkpoint_id=prov["vice_checkpoint"],
                       content_hash=prov["vice_sha256"], refreeze=True)


def load_goal_frames(rc, keys: list[str]) -> dict[str, np.ndarray]:
    """All goal images of the goal dataset, uint8 CHW, in memory (400 frames per task in the paper)."""
    from reboot_lerobot.data.reader import load_frames

    return load_frames(repo_id=rc.goal_repo_id, root=rc.goal_root, keys=keys, revision=rc.goal_revision)


def in_hand_palm_centre(object_name: str) -> np.ndarray:
    """Where the palm centre sits in the in-hand pose (the wrist holds WRIST_READY, palm up), measured in a
    render-less simulator of `object_name`: the hand settles a little under each object's weight (some 1e-7 m
    apart), and the learner of a two-machine run has no simulator of its own to read it from."""
    from reboot_lerobot.sim.simulator import HandSimulator

    sim = HandSimulator(object_name=object_name, render=False)
    try:
        sim.reset_in_palm(np.random.default_rng(0))
        return sim.palm_centre()
    finally:
        sim.close()


def make_reward(cfg: RebootTrainConfig, cameras: tuple[str, ...], image_size: int) -> RewardSource:
    """The reward `cfg.reward.type` names, for the task and object of this run."""
    if cfg.reward.type == "ground_truth":
        if not cfg.is_sim:
            raise ValueError("reward.type=ground_truth needs the simulator (robot.type=reboot_hand_sim); "
                             "the real hand learns from reward.type=vice")
        return GroundTruthReward(cfg.task, in_hand_palm_centre(getattr(cfg.robot, "object", "three_prong")))
    return ViceLoopReward(cfg.reward, cameras, image_size, cfg.seed, cfg.policy.device)


__all__ = ["GroundTruthReward", "RewardSource", "ViceLoopReward", "make_reward"]
