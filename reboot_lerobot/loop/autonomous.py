"""The autonomous REBOOT loop (the paper's Algorithm 1) on a LeRobot robot: the sim twin or the real hand.

    load prior datasets into the prior buffer (frozen rewards kept, same-object rows relabelled)
    repeat:   reset (80/20 BC mixture, retried)  ->  one in-hand episode with the RLPD policy
              -> append it to the online buffer and to this task's replay dataset (flushed at once)
              -> RLPD updates (UTD 4, 50/50 prior/online) with the live reward -> one VICE step
              -> evaluate every N steps, checkpoint
    finally:  freeze this task's rewards into its replay dataset, ready to be the next task's prior

The replay dataset is the source of truth for online data: a resumed run reloads every episode it holds, so
nothing recorded is lost or counted twice, and checkpoints stay small (weights, optimisers, counters, RNG).

The two halves of each iteration are shared by the three roles of `transport.role`: acting (reset, one
episode, an evaluation round: `acting.Acting`) runs in the local loop and in the remote actor
(`actor_role.run_actor`); learning (this module's `RebootTrainer`) runs in the local loop and in the remote
learner, fed by `acting.Acting` or by the actor's stream (`acting.RemoteActing`).
"""

from __future__ import annotations

import json
import logging
import random
import time
from dataclasses import asdict
from typing import Any

import numpy as np
import torch
from lerobot.robots.utils import make_robot_from_config
from lerobot_policy_rlpd import RLPDPolicy

from reboot_lerobot.checks import check_losses
from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.writer_lock import acquire
from reboot_lerobot.errors import NoSpaceError, no_space_in
from reboot_lerobot.failpoints import kill_point
from reboot_lerobot.hand.constants import JOINT_LOWER, JOINT_UPPER
from reboot_lerobot.hand.drop_detection import PalmDropDetector
from reboot_lerobot.hand.features import CAMERAS, NUM_JOINTS
from reboot_lerobot.learner.buffer import MixedSampler, ReplayBuffer
from reboot_lerobot.learner.metrics import MetricsLog, plot_curves, read_eval_csv, truncate_eval_csv
from reboot_lerobot.learner.rlpd import RLPDLearner
from reboot_lerobot.loop.acting import Acting, EpisodeSource, RemoteActing
from reboot_lerobot.loop.actor import (
    Act,
    ActingSettings,
    InHandActor,
    load_drop_detector,
    policy_act,
    robot_image_size,
)
from reboot_lerobot.loop.actor_role import run_actor
from reboot_lerobot.loop.checkpoint import (
    clean_stale,
    last_checkpoint,
    load_newest_intact,
    prune_checkpoints,
    restore_rng,
    rng_state,
    save_checkpoint,
)
from reboot_lerobot.loop.config import RebootTrainConfig
from reboot_lerobot.loop.episode import Episode
from reboot_lerobot.loop.policy_setup import build_policy, frame_spec
from reboot_lerobot.loop.reset_source import ResetSource, make_resetter
from reboot_lerobot.loop.reward_source import RewardSource, make_reward
from reboot_lerobot.loop.validation import EpisodeSpec
from reboot_lerobot.progress import progress_bar
from reboot_lerobot.seeding import continued_seed, restore_generator, torch_generator
from reboot_lerobot.tasks import TASK_OBJECT

logger = logging.getLogger(__name__)


def episode_arrays(episode: Episode, keys: list[str]) -> dict[str, np.ndarray]:
    """T+1 frames per key, images CHW (the buffer layout)."""
    out = {}
    for k in keys:
        arr = np.stack([f[k] for f in episode.frames])
        out[k] = np.ascontiguousarray(arr.transpose(0, 3, 1, 2)) if k.startswith(S.IMAGE_PREFIX) else arr
    return out


def eval_summary(results: list[Episode]) -> dict[str, float]:
    """Success at the end of the episode (the paper's criterion), success at any step, drops, and the mean
    final goal angle of the undropped episodes (sim: a continuous view of progress below the 5 deg success
    line)."""
    n = max(len(results), 1)
    angles = [e.final_angle_deg for e in results if not e.dropped and np.isfinite(e.final_angle_deg)]
    return {
        "success_rate": sum(e.final_success for e in results) / n,
        "any_success_rate": sum(e.any_success for e in results) / n,
        "drop_rate": sum(e.dropped for e in results) / n,
        "final_angle_deg": round(float(np.mean(angles)), 2) if angles else float("nan"),
        "eval_episodes": len(results),
    }


class _LocalSide:
    """`transport.role=local`: the robot connects here and acts with the trainer's own policy (`Acting`)."""

    endpoint = None  # no port: nothing arrives over gRPC

    def __init__(self, cfg: RebootTrainConfig, act: Act | None, reset: ResetSource | None):
        self.cfg = cfg
        self.act = act
        self.reset = reset
        self.robot = None

    def open(self, replay_features: dict) -> None:
        self.robot = make_robot_from_config(self.cfg.robot)  # held first: a failed connect() is still closed
        self.robot.connect()

    def episode_source(self, policy: RLPDPolicy, rng: np.random.Generator, generator: torch.Generator,
                       drop_detector: PalmDropDetector | None) -> EpisodeSource:
        cfg = self.cfg
        resetter = self.reset or make_resetter(cfg.reset, self.robot, rng, cfg.policy.device)
        act = self.act or policy_act(policy, cfg.policy.device, rng, generator)
        actor = InHandActor(ActingSettings.from_config(cfg), self.robot, act, drop_detector)
        return Acting(actor, resetter, cfg.reset, cfg.eval_episodes)

    def close(self) -> None:
        robot, self.robot = self.robot, None
        if robot is not None:
            try:
                robot.disconnect()
            except Exception:  # noqa: BLE001
                logger.exception("disconnecting the robot failed")


class _LearnerSide:
    """`transport.role=learner`: no robot; the actor's episodes arrive over gRPC (`RemoteActing`). The token
    is read when this side is chosen: no token, no port, and nothing else starts."""

    robot = None  # the actor's machine drives it

    def __init__(self, cfg: RebootTrainConfig):
        from reboot_lerobot.loop.transport_auth import load_token

        self.cfg = cfg
        self.token = load_token(cfg.transport.token_file)
        self.endpoint = None

    def open(self, replay_features: dict) -> None:
        from reboot_lerobot.loop.remote import LearnerEndpoint

        cfg, tc = self.cfg, self.cfg.transport
        spec = EpisodeSpec.from_features(replay_features, cfg.episode_steps, JOINT_LOWER, JOINT_UPPER)
        self.endpoint = LearnerEndpoint(tc.host, tc.port, self.token, spec, tc.push_every_s,
                                        idle_s=tc.idle_timeout_s, message_s=tc.message_timeout_s)

    def episode_source(self, policy: RLPDPolicy, rng: np.random.Generator, generator: torch.Generator,
                       drop_detector: PalmDropDetector | None) -> EpisodeSource:
        cfg = self.cfg
        return RemoteActing(self.endpoint, cfg.transport, cfg.eval_episodes, cfg.total_env_steps)

    def close(self) -> None:
        endpoint, self.endpoint = self.endpoint, None
        if endpoint is not None:
            endpoint.close()


def _acting_side(cfg: RebootTrainConfig, act: Act | None,
                 reset: ResetSource | None) -> _LocalSide | _LearnerSide:
    """The role's one choice, made where the trainer is built. The side it returns opens (`open`: the robot
    connects, or the learner's port opens) after the run's checks, gives the `EpisodeSource` once the policy
    exists, and is closed (`close`) on every exit. `act` and `reset` replace the local robot's defaults; a
    learner acts nowhere and takes neither."""
    return _LearnerSide(cfg) if cfg.transport.role == "learner" else _LocalSide(cfg, act, reset)


class RebootTrainer:
    """The learning side of Algorithm 1 (record an episode, RLPD updates, one classifier step, evaluation
    rows, checkpoints), run to completion by `run()`, which returns the evaluation rows. Its episodes come
    from an `EpisodeSource` chosen once, here, by `transport.role` (`_acting_side`): the robot (`Acting`,
    local) or the actor over gRPC (`RemoteActing`, learner)."""

    def __init__(self, cfg: RebootTrainConfig, act: Act | None = None, reset: ResetSource | None = None,
                 reward: RewardSource | None = None):
        """`act` chooses the joint targets (default: the RLPD policy, `actor.policy_act`); `reset` and
        `reward` replace the sources the config selects (`reset_source.make_resetter`,
        `reward_source.make_reward`)."""
        self.cfg = cfg
        self.out = cfg.out
        self._side = _acting_side(cfg, act, reset)  # a learner reads its token here, before any check
        from reboot_lerobot.loop import preflight

        # missing paths, goal images, classifier and cameras that do not fit: refused before anything moves
        (preflight.check_before_start if reward is None else preflight.check_local_paths)(cfg)
        self._lock = acquire(self.out, flag="--output_dir")  # one writer per run folder, for the run's life
        try:
            clean_stale(self.out)  # checkpoint folders a kill left half-written
            holds_run = (last_checkpoint(self.out) is not None or (self.out / "replay" / "meta").is_dir()
                         or (self.out / "eval.csv").exists())
            if holds_run and not cfg.resume:
                raise FileExistsError(f"{self.out} already holds a run; pass --resume=true to continue it, "
                                      f"or choose a new --output_dir")
            resuming = cfg.resume and holds_run
            self._set_up(cfg, resuming, reward)
        except BaseException:
            self._close_io()  # a port or robot opened before the failure is released, and the run folder
            raise

    @property
    def robot(self):
        """The robot this trainer drives (local, once connected); None on a learner."""
        return self._side.robot

    @property
    def endpoint(self):
        """The learner's gRPC server (once open); None in the local loop."""
        return self._side.endpoint

    def _set_up(self, cfg: RebootTrainConfig, resuming: bool, reward: RewardSource | None) -> None:
        self.rng = np.random.default_rng(cfg.seed)
        torch.manual_seed(cfg.seed)
        self.generator = torch_generator(cfg.seed, "exploration", cfg.policy.device)
        self.object_name = TASK_OBJECT[cfg.task]
        self._check_robot_object()

        drop_detector = load_drop_detector(cfg)  # a bad reference file fails before any port opens
        self.image_size = robot_image_size(cfg)
        self._side.open(self._replay_features())  # the robot connects, or the learner's port opens

        self.cameras = tuple(cfg.learner.cameras)
        self.reward: RewardSource = reward or make_reward(cfg, self.cameras, self.image_size)
        self.policy = build_policy(cfg.policy, cfg.learner, cfg.reward.type, self.image_size,
                                   self.reward.reward_floor)
        # The buffer holds what the policy sees plus what the reward reads (VICE: images; ground truth:
        # state).
        self.buffer_keys = sorted(set(self.policy.config.input_features) | set(self.reward.required_keys))
        self.learner = RLPDLearner(self.policy, reward_fn=self.reward.relabel_fn, seed=cfg.seed)
        capacity = cfg.total_env_steps + cfg.episode_steps
        self.online = ReplayBuffer(capacity, frame_spec(self.buffer_keys, self.image_size), NUM_JOINTS)
        self.prior = self._load_prior()
        self.sampler = MixedSampler(self.online, self.prior, cfg.learner.prior_fraction)
        self.episodes: EpisodeSource = self._side.episode_source(self.policy, self.rng, self.generator,
                                                                 drop_detector)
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
        # Every camera and (sim) the object state are stored, whatever this policy reads: the dataset
        # outlives it.
        return S.replay_features(self.image_size, cameras=CAMERAS, include_env_state=self.cfg.is_sim,
                                 relative_actions=self.cfg.learner.joint_step_rad is not None)

    def _open_replay_writer(self):
        from reboot_lerobot.data.writer import EpisodeWriter, ReplayWriter

        meta = {"kind": "replay", "task": self.cfg.task, "object": self.object_name,
                "reward_type": self.cfg.reward.type, "collected_by": "reboot-train",
                "prior_sources": [asdict(p) for p in self.cfg.prior]}
        writer = EpisodeWriter(self.out / "replay", self.cfg.replay_id, self._replay_features(),
                               robot_type=self.cfg.robot.type, reboot_meta=meta,
                               background=self.cfg.write_in_background is not False,
                               quarantine_damaged=self.cfg.quarantine_damaged)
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
        """Networks, optimisers and RNGs from the newest complete checkpoint; data and counters from the
        replay dataset (the source of truth); evaluations from eval.csv, each kept once."""
        # a damaged newest checkpoint: the one before it, said in the log
        found = load_newest_intact(self.out)
        ckpt = found[0] if found is not None else None
        saved_at, robot_restored = None, False
        if found is not None:
            ckpt, state, counters = found
            self.policy.load_state_dict(RLPDPolicy.from_pretrained(ckpt / "policy").state_dict())
            self.learner.load_state_dict(state["learner"])
            self.reward.load_state_dict(state.get("reward"), ckpt)
            restore_rng(state["rng"], self.rng)
            restore_generator(self.generator, state.get("generator"), "exploration")
            self.counters.update(counters)
            saved_at = int(counters.get("episodes", -1))
            robot_restored = self._restore_robot_rng(state.get("robot_rng"))
        else:
            logger.warning("%s holds no complete checkpoint (killed before the first one): resuming from "
                           "the replay dataset alone; its episodes go back into the online buffer and the "
                           "networks start afresh", self.out)
        self._reload_online_from_replay()
        done = int(self.counters["episodes"])
        if done and (saved_at != done or not robot_restored):
            self._continue_streams(done)
        n = int(self.counters["env_steps"])
        # Evaluations newer than the data went with the episodes the kill lost; they are run again when due.
        truncate_eval_csv(self.out / "eval.csv", n)
        logged = [r["env_steps"] for r in read_eval_csv(self.out / "eval.csv")] if (
            self.out / "eval.csv").exists() else []
        every = self.cfg.eval_every
        # The first evaluation not yet logged; when it is already due (killed between an episode and its
        # evaluation) run() evaluates before the next episode.
        self.counters["next_eval"] = (int(max(logged, default=0)) // every + 1) * every
        logger.info("resumed from %s at %d env steps (%d episodes in the replay dataset)",
                    ckpt or "the replay", n, self.counters["episodes"])

    def _restore_robot_rng(self, state: dict | None) -> bool:
        """Whether the robot's random stream is where the checkpoint left it (trivially so without a
        simulator)."""
        sim_rng = self.episodes.robot_rng()
        if sim_rng is None:
            return True
        if state is None:  # a checkpoint from before the simulator's stream was saved
            return False
        sim_rng.bit_generator.state = state
        return True

    def _continue_streams(self, done: int) -> None:
        """Re-seed every random stream from (seed, episodes on disk) when the saved random state is older than
        the data (no checkpoint, or episodes recorded after it): restoring it, or starting from `seed`, would
        draw the episodes after it again (same placements, same warm-up actions: bit-exact copies)."""
        seed = self.cfg.seed
        loop_rng = np.random.default_rng(continued_seed(seed, done, "loop"))
        self.rng.bit_generator.state = loop_rng.bit_generator.state
        self.generator.manual_seed(continued_seed(seed, done, "exploration"))
        for name in ("generator", "augment_generator"):
            gen = getattr(self.learner, name, None)
            if isinstance(gen, torch.Generator):
                gen.manual_seed(continued_seed(seed, done, f"learner-{name}"))
        torch.manual_seed(continued_seed(seed, done, "torch"))
        random.seed(continued_seed(seed, done, "python"))
        np.random.seed(continued_seed(seed, done, "numpy-global") & 0xFFFFFFFF)
        self.episodes.continue_streams(seed, done)  # the simulator's placements, the reset mixture's draws
        logger.info("random streams continue from the %d episodes on disk (seed %d)", done, seed)

    def _reload_online_from_replay(self) -> None:
        """Every episode already in this task's replay dataset goes back into the online buffer."""
        root = self.out / "replay"
        if not (root / "meta").is_dir() or self.replay.writer.num_episodes == 0:
            return  # killed in the first episode
        from reboot_lerobot.data.prior import PriorSource, load_prior

        data = load_prior([PriorSource(root=str(root), relabel=True)], expected=self._replay_features(),
                          rng=np.random.default_rng(0))
        n = add_prior_to_online(self.online, data, self.buffer_keys, relabel=self.reward.relabel_online)
        self.counters["env_steps"] = n
        self.counters["episodes"] = int(np.count_nonzero(data.terminated | data.truncated))

    # ------------------------------------------------------------------ one iteration of Algorithm 1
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
            check_losses(info, int(self.counters["updates"]))  # a NaN stops the run before it is checkpointed
        return info

    def evaluate(self) -> dict[str, float]:
        """One evaluation round (deterministic policy, success judged at the end of each episode); not
        stored."""
        return eval_summary(self.episodes.evaluation(int(self.counters["env_steps"])))

    def _log_unplanned_round(self, episodes: list[Episode]) -> None:
        self._log_eval(eval_summary(episodes))

    def _log_eval(self, row: dict[str, float]) -> None:
        c = self.counters
        row = {"env_steps": int(c["env_steps"]), "wall_s": round(time.perf_counter() - self._t_start, 2),
               "episodes": c["episodes"], **row}
        self.metrics.log_eval(row)
        self._bar.set_postfix(success=f"{row['success_rate']:.2f}")
        kill_point("eval.logged")  # the row is on disk, its checkpoint is not yet
        self._checkpoint()

    def _checkpoint(self) -> None:
        sim_rng = self.episodes.robot_rng()
        robot_rng = json.loads(json.dumps(sim_rng.bit_generator.state)) if sim_rng is not None else None
        state = {"learner": self.learner.state_dict(), "rng": rng_state(self.rng),
                 "generator": self.generator.get_state(), "reward": self.reward.state_dict(),
                 "robot_rng": robot_rng}
        pretrained = {"policy": self.policy, **self.reward.pretrained()}
        self.replay.writer.flush()
        save_checkpoint(self.out, int(self.counters["env_steps"]), pretrained, state, dict(self.counters))
        prune_checkpoints(self.out, self.cfg.keep_checkpoints)

    def run(self) -> list[dict[str, float]]:
        cfg, c = self.cfg, self.counters
        self._t_start = time.perf_counter() - float(c["wall_s"])
        self._bar = progress_bar(total=cfg.total_env_steps, initial=int(c["env_steps"]),
                                 desc=f"reboot-train {cfg.task}", unit="step", dynamic_ncols=True)
        failed = True
        try:
            due = c["env_steps"] >= c["next_eval"]  # due before the kill, never logged
            if due and self.episodes.catches_up_missed_eval:
                c["next_eval"] += cfg.eval_every
                self._log_eval(self.evaluate())
            while c["env_steps"] < cfg.total_env_steps:
                episode = self.episodes.training_episode(int(c["env_steps"]), c, self._log_unplanned_round)
                if episode is None:
                    continue
                self._record(episode)
                c["env_steps"] += episode.num_steps
                c["episodes"] += 1
                self._bar.update(episode.num_steps)
                info = self._learn(episode.num_steps)  # one UTD update per environment step
                info.update(self.reward.update_per_episode(self.online, self.rng))
                self.episodes.publish(self.policy)
                c["wall_s"] = time.perf_counter() - self._t_start
                self.metrics.log_train(int(c["env_steps"]),
                                       {**info, "episode_return": float(sum(episode.rewards)),
                                        "reset_failures": c["reset_failures"]})
                if c["env_steps"] >= c["next_eval"]:  # learner: the actor evaluates now, on the same schedule
                    c["next_eval"] += cfg.eval_every
                    self._log_eval(self.evaluate())
                elif c["episodes"] % cfg.checkpoint_every_episodes == 0:
                    self._checkpoint()
            c["wall_s"] = time.perf_counter() - self._t_start
            self._checkpoint()
            self._finish()
            failed = False
        except OSError as exc:  # a full disk anywhere (eval.csv, TensorBoard, a card): named with the folder
            if no_space_in(exc) and not isinstance(exc, NoSpaceError):
                raise NoSpaceError(self.out, "training",
                                   kept="every saved episode and the earlier checkpoints are intact",
                                   rerun="rerun the same command with --resume=true") from exc
            raise
        finally:
            self._bar.close()
            if failed:  # still release the port and the robot, and keep every episode already recorded
                self._close_writer_after_error()
            self._close_io()
        return read_eval_csv(self.out / "eval.csv") if (self.out / "eval.csv").exists() else []

    def _finish(self) -> None:
        self.replay.writer.close()
        kill_point("run.before_freeze")
        if self.cfg.freeze_at_end:
            self.reward.freeze(self.out / "replay", last_checkpoint(self.out))
        if (self.out / "eval.csv").exists():
            plot_curves({self.cfg.task: read_eval_csv(self.out / "eval.csv")},
                        self.out / "learning_curve.png", title=f"{self.cfg.task} (seed {self.cfg.seed})")
        self.metrics.close()

    def _close_writer_after_error(self) -> None:
        replay = getattr(self, "replay", None)
        if replay is None:
            return
        try:
            replay.writer.close()
        except Exception:  # noqa: BLE001 (the original error is the one to see; the dataset repairs itself)
            logger.exception("closing the replay dataset after an error failed; it is repaired on the next "
                             "open")

    def _close_io(self) -> None:
        """Release the run folder, and the learner's port or the robot (idempotent; every exit path calls
        it)."""
        self._lock.release()
        self._side.close()


def add_prior_to_online(buffer: ReplayBuffer, data, keys: list[str], relabel: bool) -> int:
    """Append the episodes of a loaded replay dataset (all transitions, in order) to an online buffer."""
    ends = np.flatnonzero(np.asarray(data.terminated) | np.asarray(data.truncated))
    start = 0
    for end in ends:
        rows = np.arange(start, end + 1)
        frames = np.concatenate([data.obs_index[rows], data.next_obs_index[rows[-1:]]])
        obs = {k: data.observations[k][frames] for k in keys}
        buffer.add_episode(obs, data.actions[rows], data.rewards[rows], data.terminated[rows],
                           data.truncated[rows], relabel=relabel)
        start = end + 1
    return int(start)


def train(cfg: RebootTrainConfig) -> list[dict[str, float]]:
    """`reboot-train`: the whole loop here (`transport.role=local`), or one side of an actor/learner pair."""
    if cfg.transport.role == "actor":
        run_actor(cfg)
        return []
    return RebootTrainer(cfg).run()
