"""The autonomous REBOOT loop (the paper's Algorithm 1) on a LeRobot robot: the sim twin or the real hand.

    load prior datasets into the prior buffer (frozen rewards kept, same-object rows relabelled)
    repeat:   reset (80/20 BC mixture, retried)  ->  one in-hand episode with the RLPD policy
              -> append it to the online buffer and to this task's replay dataset (flushed at once)
              -> RLPD updates (UTD 4, 50/50 prior/online) with the live reward -> one VICE step
              -> evaluate every N steps, checkpoint
    finally:  freeze this task's rewards into its replay dataset, ready to be the next task's prior

The replay dataset is the source of truth for online data: a resumed run reloads every episode it holds, so
nothing recorded is lost or counted twice, and checkpoints stay small (weights, optimisers, counters, RNG).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import asdict
from typing import Any

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.robots.utils import make_robot_from_config
from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy

from reboot_lerobot.data import schemas as S
from reboot_lerobot.hand.drop_detection import PalmDropDetector
from reboot_lerobot.hand.features import CAMERAS, NUM_JOINTS, STATE_DIM
from reboot_lerobot.progress import progress_bar
from reboot_lerobot.rl.buffer import MixedSampler, ReplayBuffer
from reboot_lerobot.rl.checkpoint import (
    last_checkpoint,
    load_checkpoint,
    prune_checkpoints,
    restore_rng,
    rng_state,
    save_checkpoint,
)
from reboot_lerobot.rl.episode import (
    ENV_STATE_KEY,
    STATE_KEY,
    Episode,
    frames_to_batch,
    image_key,
    run_in_hand_episode,
)
from reboot_lerobot.rl.learner import RLPDLearner
from reboot_lerobot.rl.metrics import MetricsLog, plot_curves, read_eval_csv, truncate_eval_csv
from reboot_lerobot.rl.resets import make_resetter
from reboot_lerobot.rl.rewards import make_reward
from reboot_lerobot.rl.train_config import RebootTrainConfig
from reboot_lerobot.seeding import restore_generator, torch_generator
from reboot_lerobot.sim.simulator import JOINT_LOWER, JOINT_UPPER, WRIST_READY
from reboot_lerobot.sim.success import TASK_OBJECT

logger = logging.getLogger(__name__)

ENV_STATE_DIM = 13


def policy_input_features(cfg: RebootTrainConfig, image_size: int) -> dict[str, PolicyFeature]:
    feats = {STATE_KEY: PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,))}
    if cfg.learner.use_object_state:
        feats[ENV_STATE_KEY] = PolicyFeature(type=FeatureType.ENV, shape=(ENV_STATE_DIM,))
    if cfg.learner.use_images:
        for cam in cfg.learner.cameras:
            feats[image_key(cam)] = PolicyFeature(type=FeatureType.VISUAL, shape=(3, image_size, image_size))
    return feats


def frame_spec(keys: list[str], image_size: int) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    sizes = {STATE_KEY: (STATE_DIM,), ENV_STATE_KEY: (ENV_STATE_DIM,)}
    return {k: ((3, image_size, image_size), np.dtype(np.uint8)) if k.startswith(S.IMAGE_PREFIX)
            else (sizes[k], np.dtype(np.float32)) for k in keys}


def update_settings(cfg: RebootTrainConfig, reward_floor: float | None) -> dict:
    """The RLPD update settings this run decides, whether the networks are new or fine-tuned from another run."""
    lc = cfg.learner
    return dict(device=lc.device, utd_ratio=lc.utd_ratio, batch_size=lc.batch_size, discount=lc.discount,
                backup_entropy=cfg.reward.type != "vice",  # RLPD/SERL: no entropy backup with classifier rewards
                reward_floor=reward_floor)


def build_policy(cfg: RebootTrainConfig, image_size: int, reward_floor: float | None = None) -> RLPDPolicy:
    """The in-hand RLPD policy over the 16 finger joints (the wrist holds still in the in-hand phase).

    `reward_floor`: the reward source's floor, under which a drop is valued (`RLPDConfig.reward_floor`); the actor,
    which only acts, may leave it None. A policy fine-tuned from another run keeps its networks and takes this
    run's update settings (its compile / bf16 options, fixed when its networks were built, stay as they were)."""
    lc = cfg.learner
    if lc.fine_tune_from:
        policy = RLPDPolicy.from_pretrained(lc.fine_tune_from)
        expected = set(policy_input_features(cfg, image_size))
        if set(policy.config.input_features) != expected:
            raise ValueError(f"learner.fine_tune_from={lc.fine_tune_from} takes inputs "
                             f"{sorted(policy.config.input_features)}, this run feeds {sorted(expected)}")
        # replace() re-runs the config's checks; the networks' shape fields are untouched
        policy.config = dataclasses.replace(policy.config, **update_settings(cfg, reward_floor))
        return policy.to(lc.device)
    pcfg = RLPDConfig(
        input_features=policy_input_features(cfg, image_size),
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(NUM_JOINTS,))},
        action_low=[float(x) for x in JOINT_LOWER],
        action_high=[float(x) for x in JOINT_UPPER],
        image_encoder=lc.image_encoder,
        pretrained_encoder_weights=lc.pretrained_encoder_weights,
        init_temperature=lc.init_temperature,
        compile=lc.compile,
        bf16_matmul=lc.bf16_matmul,
        push_to_hub=False,
        **update_settings(cfg, reward_floor),
    )
    return RLPDPolicy(pcfg)


def episode_arrays(episode: Episode, keys: list[str]) -> dict[str, np.ndarray]:
    """T+1 frames per key, images CHW (the buffer layout)."""
    out = {}
    for k in keys:
        arr = np.stack([f[k] for f in episode.frames])
        out[k] = np.ascontiguousarray(arr.transpose(0, 3, 1, 2)) if k.startswith(S.IMAGE_PREFIX) else arr
    return out


def policy_action(policy: RLPDPolicy, frame: dict[str, np.ndarray], device: str, explore: bool, warm_up: bool,
                  rng: np.random.Generator, generator: torch.Generator) -> np.ndarray:
    """16 joint targets for one frame: uniform random during the warm-up, a policy sample while exploring, the
    deterministic mode for evaluation. Shared by the local loop and the remote actor, so both act alike."""
    if warm_up:
        return rng.uniform(JOINT_LOWER, JOINT_UPPER)
    keys = policy.config.input_features
    batch = frames_to_batch([{k: frame[k] for k in keys}], device)
    out = policy.sample_action(batch, generator) if explore else _mode(policy, batch)
    return out[0].cpu().numpy()


def _mode(policy: RLPDPolicy, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    was_training = policy.training
    policy.eval()
    try:
        return policy.select_action(batch)
    finally:
        policy.train(was_training)


def eval_summary(results: list[Episode]) -> dict[str, float]:
    """Success at the end of the episode (the paper's criterion), success at any step, drops, and the mean final
    goal angle of the undropped episodes (sim: a continuous view of progress below the 5 deg success line)."""
    n = max(len(results), 1)
    angles = [e.final_angle_deg for e in results if not e.dropped and np.isfinite(e.final_angle_deg)]
    return {
        "success_rate": sum(e.final_success for e in results) / n,
        "any_success_rate": sum(e.any_success for e in results) / n,
        "drop_rate": sum(e.dropped for e in results) / n,
        "final_angle_deg": round(float(np.mean(angles)), 2) if angles else float("nan"),
        "eval_episodes": len(results),
    }


class RebootTrainer:
    """Runs `RebootTrainConfig` to completion; `run()` returns the evaluation rows."""

    def __init__(self, cfg: RebootTrainConfig):
        self.cfg = cfg
        self.out = cfg.out
        self.out.mkdir(parents=True, exist_ok=True)
        resuming = cfg.resume and last_checkpoint(self.out) is not None
        if not resuming and (self.out / "checkpoints").exists():
            raise FileExistsError(f"{self.out} already holds a run; pass --resume=true to continue it, or choose a "
                                  f"new --output_dir")
        if cfg.torch_threads:
            torch.set_num_threads(cfg.torch_threads)
        self.rng = np.random.default_rng(cfg.seed)
        torch.manual_seed(cfg.seed)
        self.generator = torch_generator(cfg.seed, "exploration", cfg.learner.device)
        self.object_name = TASK_OBJECT[cfg.task]
        self._check_robot_object()

        self.drop_detector = load_drop_detector(cfg)  # a bad reference file fails before any port opens
        # A learner on another machine has no robot: episodes arrive over gRPC from the actor.
        self.remote = None
        self.robot = None
        if cfg.transport.role == "learner":
            from reboot_lerobot.rl.remote import LearnerEndpoint

            self.remote = LearnerEndpoint("0.0.0.0", cfg.transport.port, cfg.transport.push_every_s)
        else:
            self.robot = make_robot_from_config(cfg.robot)
            self.robot.connect()
        self.image_size = int(getattr(cfg.robot, "image_size", 128))
        self.realtime = cfg.realtime if cfg.realtime is not None else not cfg.is_sim
        self.fps = 10.0 if self.realtime else None
        self.wrist_hold = np.array(WRIST_READY) if cfg.is_sim else None

        self.cameras = tuple(cfg.learner.cameras)
        self.reward = make_reward(cfg, self.robot, self.cameras, self.image_size)
        self.policy = build_policy(cfg, self.image_size, self.reward.reward_floor)
        # The buffer holds what the policy sees plus what the reward reads (VICE: images; ground truth: state).
        self.buffer_keys = sorted(set(self.policy.config.input_features) | set(self.reward.required_keys))
        self.learner = RLPDLearner(self.policy, reward_fn=self.reward.relabel_fn, seed=cfg.seed)
        capacity = cfg.total_env_steps + cfg.episode_steps
        self.online = ReplayBuffer(capacity, frame_spec(self.buffer_keys, self.image_size), NUM_JOINTS)
        self.prior = self._load_prior()
        self.sampler = MixedSampler(self.online, self.prior, cfg.learner.prior_fraction)
        self.resetter = make_resetter(cfg, self.robot, self.rng) if self.robot is not None else None
        self._eval_inbox: list[Episode] = []
        self._failed_in_a_row = 0
        self.metrics = MetricsLog(self.out, tensorboard=cfg.tensorboard, wandb_project=cfg.wandb_project,
                                  run_name=f"{cfg.task}-seed{cfg.seed}")
        self.counters: dict[str, Any] = {"env_steps": 0, "episodes": 0, "updates": 0, "reset_failures": 0,
                                         "reset_attempts": 0, "wall_s": 0.0, "next_eval": cfg.eval_every}
        self.replay = self._open_replay_writer()  # repairs an episode cut short by a kill, before reloading
        if resuming:
            self._resume()

    # ------------------------------------------------------------------ set-up
    def _check_robot_object(self) -> None:
        obj = getattr(self.cfg.robot, "object", None)
        if obj is not None and obj != self.object_name:
            raise ValueError(f"task {self.cfg.task} is for the {self.object_name}, but robot.object={obj}; "
                             f"set --robot.object={self.object_name}")

    def _replay_features(self) -> dict:
        # Every camera and (sim) the object state are stored, whatever this policy reads: the dataset outlives it.
        return S.replay_features(self.image_size, cameras=CAMERAS, include_env_state=self.cfg.is_sim)

    def _open_replay_writer(self):
        from reboot_lerobot.data.writer import EpisodeWriter, ReplayWriter

        meta = {"kind": "replay", "task": self.cfg.task, "object": self.object_name,
                "reward_type": self.cfg.reward.type, "collected_by": "reboot-train",
                "prior_sources": [asdict(p) for p in self.cfg.prior]}
        writer = EpisodeWriter(self.out / "replay", self.cfg.replay_id, self._replay_features(),
                               robot_type=self.cfg.robot.type, reboot_meta=meta)
        return ReplayWriter(writer, task=self.cfg.task)

    def _load_prior(self) -> ReplayBuffer | None:
        if not self.cfg.prior:
            return None
        from reboot_lerobot.data.prior import load_prior

        sources = [p.to_source() for p in self.cfg.prior]
        data = load_prior(sources, expected=self._replay_features(), rng=self.rng)
        logger.info("prior buffer: %d transitions from %d datasets", len(data.rewards), len(sources))
        return ReplayBuffer.from_prior(data, keys=self.buffer_keys)

    def _resume(self) -> None:
        ckpt = last_checkpoint(self.out)
        state, counters = load_checkpoint(ckpt)
        self.policy.load_state_dict(RLPDPolicy.from_pretrained(ckpt / "policy").state_dict())
        self.learner.load_state_dict(state["learner"])
        self.reward.load_state_dict(state.get("reward"), ckpt)
        restore_rng(state["rng"], self.rng)
        restore_generator(self.generator, state.get("generator"), "exploration")
        self.counters.update(counters)
        truncate_eval_csv(self.out / "eval.csv", int(counters["env_steps"]))
        self._reload_online_from_replay()
        logger.info("resumed from %s at %d env steps (%d episodes in the replay dataset)", ckpt,
                    self.counters["env_steps"], self.counters["episodes"])

    def _reload_online_from_replay(self) -> None:
        """Every episode already in this task's replay dataset goes back into the online buffer."""
        root = self.out / "replay"
        if not (root / "meta").is_dir():
            return
        from reboot_lerobot.data.prior import PriorSource, load_prior

        data = load_prior([PriorSource(root=str(root), relabel=True)], expected=self._replay_features(),
                          rng=np.random.default_rng(0))
        n = add_prior_to_online(self.online, data, self.buffer_keys, relabel=self.reward.relabel_online)
        self.counters["env_steps"] = n
        self.counters["episodes"] = int(np.count_nonzero(data.terminated | data.truncated))
        every = self.cfg.eval_every
        self.counters["next_eval"] = max(int(self.counters["next_eval"]), (n // every + 1) * every)

    # ------------------------------------------------------------------ acting
    def _act(self, frame: dict[str, np.ndarray], explore: bool) -> np.ndarray:
        warm_up = explore and self.counters["env_steps"] < self.cfg.start_steps
        return policy_action(self.policy, frame, self.cfg.learner.device, explore, warm_up, self.rng, self.generator)

    def _wrist_hold(self) -> np.ndarray:
        if self.wrist_hold is not None:
            return self.wrist_hold
        return _wrist_of(self.robot)  # the real arm holds where the reset left it

    def _episode(self, explore: bool) -> Episode:
        return run_in_hand_episode(
            self.robot, lambda f: self._act(f, explore), lambda f: 0.0, self.cfg.task, self.cfg.episode_steps,
            self._wrist_hold(), cameras=CAMERAS, privileged=self.cfg.is_sim, fps=self.fps,
            drop_detector=self.drop_detector,
        )

    # ------------------------------------------------------------------ one iteration of Algorithm 1
    def _reset(self) -> bool:
        result = self.resetter()
        self.counters["reset_attempts"] += result.attempts
        if not result.success:
            self.counters["reset_failures"] += 1
        return result.success

    def _record(self, episode: Episode) -> None:
        rewards, source = self.reward.collect_rewards(episode)
        episode.rewards = list(rewards)
        for t in range(episode.num_steps):
            self.replay.add_step(episode.frames[t], episode.actions[t], float(rewards[t]),
                                 success=episode.success[t], reward_source=source)
        self.replay.end_episode(episode.frames[-1], terminated=episode.terminated[-1],
                                truncated=episode.truncated[-1])
        self.online.add_episode(episode_arrays(episode, self.buffer_keys), np.stack(episode.actions),
                                np.asarray(rewards, np.float32), np.asarray(episode.terminated),
                                np.asarray(episode.truncated), relabel=self.reward.relabel_online)

    def _learn(self, num_updates: int) -> dict[str, float]:
        info: dict[str, float] = {}
        if self.counters["env_steps"] < self.cfg.start_steps:
            return info
        utd = self.learner.cfg.utd_ratio  # the policy's update settings (build_policy puts the run's there)
        n = utd * self.learner.cfg.batch_size
        for _ in range(num_updates):
            info = self.learner.update(self.sampler.sample(n, self.rng, minibatches=utd))
            self.counters["updates"] += 1
        return info

    def evaluate(self) -> dict[str, float]:
        """Deterministic policy, ground truth success at the end of each episode (sim); not stored."""
        return eval_summary(self.eval_episodes(self.cfg.eval_episodes))

    def eval_episodes(self, n: int) -> list[Episode]:
        results = []
        for i in range(n):
            if not self.resetter.for_eval(seed=10_000 + i):
                continue
            results.append(self._episode(explore=False))
        return results

    def _next_training_episode(self) -> Episode | None:
        """Local: reset, then one exploring episode (None if the reset failed). Learner: the actor's next
        training episode; evaluation episodes that arrive meanwhile are logged once a full round is in."""
        if self.remote is None:
            if not self._reset():
                self._failed_in_a_row += 1
                rc = self.cfg.reset
                if self._failed_in_a_row >= rc.max_consecutive_failures:
                    raise RuntimeError(
                        f"{self._failed_in_a_row} resets in a row failed all {rc.max_attempts} attempts; check the "
                        f"reset policies with reboot-eval-reset, train them longer (reboot-train-reset --steps), "
                        f"or raise --reset.max_consecutive_failures")
                logger.warning("reset failed after %d attempts; trying again", rc.max_attempts)
                return None
            self._failed_in_a_row = 0
            return self._episode(explore=True)
        while True:
            episode, is_eval = self.remote.next_episode(timeout=self.cfg.transport.timeout_s)
            if not is_eval:
                return episode
            self._eval_inbox.append(episode)
            if len(self._eval_inbox) >= self.cfg.eval_episodes:
                self._log_eval(eval_summary(self._eval_inbox))
                self._eval_inbox = []

    def _log_eval(self, row: dict[str, float]) -> None:
        c = self.counters
        row = {"env_steps": int(c["env_steps"]), "wall_s": round(time.perf_counter() - self._t_start, 2),
               "episodes": c["episodes"], **row}
        self.metrics.log_eval(row)
        self._bar.set_postfix(success=f"{row['success_rate']:.2f}")
        self._checkpoint()

    def _checkpoint(self) -> None:
        state = {"learner": self.learner.state_dict(), "rng": rng_state(self.rng),
                 "generator": self.generator.get_state(), "reward": self.reward.state_dict()}
        pretrained = {"policy": self.policy, **self.reward.pretrained()}
        self.replay.writer.flush()
        save_checkpoint(self.out, int(self.counters["env_steps"]), pretrained, state, dict(self.counters))
        prune_checkpoints(self.out, self.cfg.keep_checkpoints)

    def run(self) -> list[dict[str, float]]:
        cfg, c = self.cfg, self.counters
        self._t_start = time.perf_counter() - float(c["wall_s"])
        self._bar = progress_bar(total=cfg.total_env_steps, initial=int(c["env_steps"]), desc=f"reboot-train {cfg.task}",
                         unit="step", dynamic_ncols=True)
        try:
            while c["env_steps"] < cfg.total_env_steps:
                episode = self._next_training_episode()
                if episode is None:
                    continue
                self._record(episode)
                c["env_steps"] += episode.num_steps
                c["episodes"] += 1
                self._bar.update(episode.num_steps)
                info = self._learn(episode.num_steps)  # one UTD update per environment step
                info.update(self.reward.update_per_episode(self.online, self.rng))
                if self.remote is not None:
                    self.remote.publish(self.policy.state_dict())
                c["wall_s"] = time.perf_counter() - self._t_start
                self.metrics.log_train(int(c["env_steps"]), {**info, "episode_return": float(sum(episode.rewards)),
                                                             "reset_failures": c["reset_failures"]})
                if self.remote is None and c["env_steps"] >= c["next_eval"]:
                    c["next_eval"] += cfg.eval_every
                    self._log_eval(self.evaluate())
                elif c["episodes"] % cfg.checkpoint_every_episodes == 0:
                    self._checkpoint()
            c["wall_s"] = time.perf_counter() - self._t_start
            self._checkpoint()
        finally:
            self._bar.close()
        self._finish()
        return read_eval_csv(self.out / "eval.csv") if (self.out / "eval.csv").exists() else []

    def _finish(self) -> None:
        self.replay.writer.close()
        if self.cfg.freeze_at_end:
            self.reward.freeze(self.out / "replay", self.out / "checkpoints" / "last")
        if (self.out / "eval.csv").exists():
            plot_curves({self.cfg.task: read_eval_csv(self.out / "eval.csv")}, self.out / "learning_curve.png",
                        title=f"{self.cfg.task} (seed {self.cfg.seed})")
        self.metrics.close()
        if self.robot is not None:
            self.robot.disconnect()
        if self.remote is not None:
            self.remote.close()


def run_actor(cfg: RebootTrainConfig) -> int:
    """The robot side of a two-process run: resets, in-hand episodes with the latest weights from the learner,
    evaluation rounds every `eval_every` steps; every episode is streamed to the learner. Returns env steps."""
    from reboot_lerobot.rl.remote import ActorEndpoint

    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    rng = np.random.default_rng(cfg.seed + 7919)  # the actor's own stream: exploration noise, random warm-up
    generator = torch_generator(cfg.seed, "actor-exploration", cfg.learner.device)
    drop_detector = load_drop_detector(cfg)  # before the robot connects
    robot = make_robot_from_config(cfg.robot)
    robot.connect()
    image_size = int(getattr(cfg.robot, "image_size", 128))
    policy = build_policy(cfg, image_size)
    resetter = make_resetter(cfg, robot, rng)
    endpoint = ActorEndpoint(cfg.transport.host, cfg.transport.port)
    wrist = np.array(WRIST_READY) if cfg.is_sim else None
    realtime = cfg.realtime if cfg.realtime is not None else not cfg.is_sim
    steps, next_eval = 0, cfg.eval_every

    def episode(explore: bool) -> Episode:
        def act(frame: dict[str, np.ndarray]) -> np.ndarray:
            warm_up = explore and steps < cfg.start_steps
            return policy_action(policy, frame, cfg.learner.device, explore, warm_up, rng, generator)

        hold = wrist if wrist is not None else _wrist_of(robot)
        return run_in_hand_episode(robot, act, lambda f: 0.0, cfg.task, cfg.episode_steps, hold, cameras=CAMERAS,
                                   privileged=cfg.is_sim, fps=10.0 if realtime else None,
                                   drop_detector=drop_detector)

    try:
        with progress_bar(total=cfg.total_env_steps, desc=f"reboot-train actor {cfg.task}", unit="step") as bar:
            while steps < cfg.total_env_steps:
                weights = endpoint.latest_weights()
                if weights is not None:
                    policy.load_state_dict(weights)
                if not resetter().success:
                    continue
                ep = episode(explore=True)
                endpoint.send_episode(ep)
                steps += ep.num_steps
                bar.update(ep.num_steps)
                if steps >= next_eval:
                    next_eval += cfg.eval_every
                    for i in range(cfg.eval_episodes):
                        if resetter.for_eval(seed=10_000 + i):
                            endpoint.send_episode(episode(explore=False), is_eval=True)
    finally:
        endpoint.close()
        robot.disconnect()
    return steps


def load_drop_detector(cfg: RebootTrainConfig) -> PalmDropDetector | None:
    """The real hand's palm-camera drop detector (checked before the robot connects); None in sim."""
    if cfg.is_sim or cfg.drop_reference is None:
        return None
    return PalmDropDetector.load(cfg.drop_reference)


def _wrist_of(robot) -> np.ndarray:
    from reboot_lerobot.rl.episode import wrist_position

    return wrist_position(robot.get_observation())


def add_prior_to_online(buffer: ReplayBuffer, data, keys: list[str], relabel: bool) -> int:
    """Append the episodes of a loaded replay dataset (all transitions, in order) to an online buffer."""
    ends = np.flatnonzero(np.asarray(data.terminated) | np.asarray(data.truncated))
    start = 0
    for end in ends:
        rows = np.arange(start, end + 1)
        frames = np.concatenate([data.obs_index[rows], data.next_obs_index[rows[-1:]]])
        obs = {k: data.observations[k][frames] for k in keys}
        buffer.add_episode(obs, data.actions[rows], data.rewards[rows], data.terminated[rows], data.truncated[rows],
                           relabel=relabel)
        start = end + 1
    return int(start)


def train(cfg: RebootTrainConfig) -> list[dict[str, float]]:
    """`reboot-train`: the whole loop here (`transport.role=local`), or one side of an actor/learner pair."""
    if cfg.transport.role == "actor":
        run_actor(cfg)
        return []
    return RebootTrainer(cfg).run()
