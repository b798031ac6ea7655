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
import json
import logging
import random
import time
from dataclasses import asdict
from typing import Any

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.robots.utils import make_robot_from_config
from lerobot_policy_rlpd import RLPDPolicy

from reboot_lerobot.checks import check_losses
from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.readable import check_pretrained
from reboot_lerobot.data.writer_lock import acquire
from reboot_lerobot.errors import NoSpaceError, no_space_in
from reboot_lerobot.failpoints import kill_point
from reboot_lerobot.hand.constants import JOINT_LOWER, JOINT_UPPER
from reboot_lerobot.hand.features import CAMERAS, NUM_JOINTS, STATE_DIM
from reboot_lerobot.learner.buffer import MixedSampler, ReplayBuffer
from reboot_lerobot.learner.metrics import MetricsLog, plot_curves, read_eval_csv, truncate_eval_csv
from reboot_lerobot.learner.policy_config import plain_rlpd_config
from reboot_lerobot.learner.rlpd import RLPDLearner
from reboot_lerobot.loop.actor import Act, InHandActor, load_drop_detector, policy_act, robot_image_size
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
from reboot_lerobot.loop.episode import (
    ENV_STATE_KEY,
    STATE_KEY,
    Episode,
    image_key,
)
from reboot_lerobot.loop.reset_source import ResetSource, make_resetter
from reboot_lerobot.loop.reward_source import RewardSource, make_reward
from reboot_lerobot.loop.validation import EpisodeSpec
from reboot_lerobot.progress import progress_bar
from reboot_lerobot.seeding import continued_seed, restore_generator, torch_generator
from reboot_lerobot.tasks import EVAL_SEED_BASE, TASK_OBJECT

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


# What a policy fine-tuned from another run takes from this run's `--policy.*` (its networks stay as they were).
RUN_SETTINGS = ("device", "utd_ratio", "batch_size", "discount")


def derived_settings(cfg: RebootTrainConfig, reward_floor: float | None) -> dict:
    """The policy fields the loop decides from the rest of the run, whatever `--policy.*` says."""
    return dict(backup_entropy=cfg.reward.type != "vice",  # RLPD/SERL: no entropy backup with classifier rewards
                reward_floor=reward_floor, push_to_hub=False)  # the loop saves checkpoints; it never pushes


def build_policy(cfg: RebootTrainConfig, image_size: int, reward_floor: float | None = None) -> RLPDPolicy:
    """The in-hand RLPD policy over the 16 finger joints (the wrist holds still in the in-hand phase).

    `cfg.policy` gives every RLPD setting; the loop fills the features, the joint bounds, the entropy backup and
    `reward_floor` (the reward source's floor, under which a drop is valued; the actor, which only acts, may leave
    it None). A policy fine-tuned from another run keeps its networks and takes this run's `RUN_SETTINGS` (its
    compile / bf16 options, fixed when its networks were built, stay as they were)."""
    lc = cfg.learner
    if lc.fine_tune_from:
        check_pretrained(lc.fine_tune_from, "pass another checkpoint's policy folder, or restore this one")
        policy = RLPDPolicy.from_pretrained(lc.fine_tune_from)
        expected = set(policy_input_features(cfg, image_size))
        if set(policy.config.input_features) != expected:
            raise ValueError(f"learner.fine_tune_from={lc.fine_tune_from} takes inputs "
                             f"{sorted(policy.config.input_features)}, this run feeds {sorted(expected)}")
        # replace() re-runs the config's checks; the networks' shape fields are untouched
        run = {name: getattr(cfg.policy, name) for name in RUN_SETTINGS}
        policy.config = dataclasses.replace(policy.config, **run, **derived_settings(cfg, reward_floor))
        return policy.to(cfg.policy.device)
    pcfg = plain_rlpd_config(
        cfg.policy,
        input_features=policy_input_features(cfg, image_size),
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(NUM_JOINTS,))},
        action_low=[float(x) for x in JOINT_LOWER],
        action_high=[float(x) for x in JOINT_UPPER],
        **derived_settings(cfg, reward_floor),
    )
    return RLPDPolicy(pcfg)


def episode_arrays(episode: Episode, keys: list[str]) -> dict[str, np.ndarray]:
    """T+1 frames per key, images CHW (the buffer layout)."""
    out = {}
    for k in keys:
        arr = np.stack([f[k] for f in episode.frames])
        out[k] = np.ascontiguousarray(arr.transpose(0, 3, 1, 2)) if k.startswith(S.IMAGE_PREFIX) else arr
    return out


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

    def __init__(self, cfg: RebootTrainConfig, act: Act | None = None, reset: ResetSource | None = None,
                 reward: RewardSource | None = None):
        """`act` chooses the joint targets (default: the RLPD policy, `actor.policy_act`); `reset` and `reward`
        replace the sources the config selects (`reset_source.make_resetter`, `reward_source.make_reward`)."""
        self.cfg = cfg
        self.out = cfg.out
        self.remote = None
        self.robot = None
        token = None
        if cfg.transport.role == "learner":  # no token, no port: fail before anything starts
            from reboot_lerobot.loop.transport_auth import load_token

            token = load_token(cfg.transport.token_file)
        from reboot_lerobot.loop import preflight

        # missing paths, goal images, classifier and cameras that do not fit: refused before anything moves
        (preflight.check_before_start if reward is None else preflight.check_local_paths)(cfg)
        self._lock = acquire(self.out, flag="--output_dir")  # one writer per run folder, for the run's life
        try:
            clean_stale(self.out)  # checkpoint folders a kill left half-written
            holds_run = (last_checkpoint(self.out) is not None or (self.out / "replay" / "meta").is_dir()
                         or (self.out / "eval.csv").exists())
            if holds_run and not cfg.resume:
                raise FileExistsError(f"{self.out} already holds a run; pass --resume=true to continue it, or "
                                      f"choose a new --output_dir")
            resuming = cfg.resume and holds_run
            self._set_up(cfg, token, resuming, act, reset, reward)
        except BaseException:
            self._close_io()  # a port or robot opened before the failure is released, and the run folder
            raise

    def _set_up(self, cfg: RebootTrainConfig, token: str | None, resuming: bool, act: Act | None,
                reset: ResetSource | None, reward: RewardSource | None) -> None:
        if cfg.torch_threads:
            torch.set_num_threads(cfg.torch_threads)
        self.rng = np.random.default_rng(cfg.seed)
        torch.manual_seed(cfg.seed)
        self.generator = torch_generator(cfg.seed, "exploration", cfg.policy.device)
        self.object_name = TASK_OBJECT[cfg.task]
        self._check_robot_object()

        drop_detector = load_drop_detector(cfg)  # a bad reference file fails before any port opens
        self.image_size = robot_image_size(cfg)
        # A learner on another machine has no robot: episodes arrive over gRPC from the actor.
        if cfg.transport.role == "learner":
            from reboot_lerobot.loop.remote import LearnerEndpoint

            spec = EpisodeSpec.from_features(self._replay_features(), cfg.episode_steps, JOINT_LOWER, JOINT_UPPER)
            tc = cfg.transport
            self.remote = LearnerEndpoint(tc.host, tc.port, token, spec, tc.push_every_s, idle_s=tc.idle_timeout_s,
                                          message_s=tc.message_timeout_s)
        else:
            self.robot = make_robot_from_config(cfg.robot)
            self.robot.connect()

        self.cameras = tuple(cfg.learner.cameras)
        self.reward: RewardSource = reward or make_reward(cfg, self.robot, self.cameras, self.image_size)
        self.policy = build_policy(cfg, self.image_size, self.reward.reward_floor)
        # The buffer holds what the policy sees plus what the reward reads (VICE: images; ground truth: state).
        self.buffer_keys = sorted(set(self.policy.config.input_features) | set(self.reward.required_keys))
        self.learner = RLPDLearner(self.policy, reward_fn=self.reward.relabel_fn, seed=cfg.seed)
        capacity = cfg.total_env_steps + cfg.episode_steps
        self.online = ReplayBuffer(capacity, frame_spec(self.buffer_keys, self.image_size), NUM_JOINTS)
        self.prior = self._load_prior()
        self.sampler = MixedSampler(self.online, self.prior, cfg.learner.prior_fraction)
        self.resetter: ResetSource | None = reset or (make_resetter(cfg, self.robot, self.rng)
                                                      if self.robot is not None else None)
        act = act or policy_act(self.policy, cfg.policy.device, self.rng, self.generator)
        self.actor = InHandActor(cfg, self.robot, act, drop_detector) if self.robot is not None else None
        self._pending: Episode | None = None  # learner: a training episode that arrived to end an eval round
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
        """Networks, optimisers and RNGs from the newest complete checkpoint; data and counters from the replay
        dataset (the source of truth); evaluations from eval.csv, each kept once."""
        found = load_newest_intact(self.out)  # a damaged newest checkpoint: the one before it, said in the log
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
            logger.warning("%s holds no complete checkpoint (killed before the first one): resuming from the "
                           "replay dataset alone; its episodes go back into the online buffer and the networks "
                           "start afresh", self.out)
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
        logger.info("resumed from %s at %d env steps (%d episodes in the replay dataset)", ckpt or "the replay",
                    n, self.counters["episodes"])

    def _sim_rng(self) -> np.random.Generator | None:
        """The simulator's own generator (object placements of oracle and scripted resets); None on the real hand."""
        return getattr(getattr(self.robot, "simulator", None), "rng", None)

    def _restore_robot_rng(self, state: dict | None) -> bool:
        """Whether the robot's random stream is where the checkpoint left it (trivially so without a simulator)."""
        sim_rng = self._sim_rng()
        if sim_rng is None:
            return True
        if state is None:  # a checkpoint from before the simulator's stream was saved
            return False
        sim_rng.bit_generator.state = state
        return True

    def _continue_streams(self, done: int) -> None:
        """Re-seed every random stream from (seed, episodes on disk) when the saved random state is older than the
        data (no checkpoint, or episodes recorded after it): restoring it, or starting from `seed`, would draw the
        episodes after it again (same placements, same warm-up actions: bit-exact copies)."""
        seed = self.cfg.seed
        self.rng.bit_generator.state = np.random.default_rng(continued_seed(seed, done, "loop")).bit_generator.state
        self.generator.manual_seed(continued_seed(seed, done, "exploration"))
        for name in ("generator", "augment_generator"):
            gen = getattr(self.learner, name, None)
            if isinstance(gen, torch.Generator):
                gen.manual_seed(continued_seed(seed, done, f"learner-{name}"))
        torch.manual_seed(continued_seed(seed, done, "torch"))
        random.seed(continued_seed(seed, done, "python"))
        np.random.seed(continued_seed(seed, done, "numpy-global") & 0xFFFFFFFF)
        sim_rng = self._sim_rng()
        if sim_rng is not None:
            sim_rng.bit_generator.state = np.random.default_rng(
                continued_seed(seed, done, "robot")).bit_generator.state
        mixture = getattr(getattr(self.resetter, "runner", None), "mixture", None)
        if mixture is not None:
            mixture.rng = np.random.default_rng(continued_seed(seed, done, "reset-mixture"))
        logger.info("random streams continue from the %d episodes on disk (seed %d)", done, seed)

    def _reload_online_from_replay(self) -> None:
        """Every episode already in this task's replay dataset goes back into the online buffer."""
        root = self.out / "replay"
        if not (root / "meta").is_dir() or self.replay.writer.num_episodes == 0:  # killed in the first episode
            return
        from reboot_lerobot.data.prior import PriorSource, load_prior

        data = load_prior([PriorSource(root=str(root), relabel=True)], expected=self._replay_features(),
                          rng=np.random.default_rng(0))
        n = add_prior_to_online(self.online, data, self.buffer_keys, relabel=self.reward.relabel_online)
        self.counters["env_steps"] = n
        self.counters["episodes"] = int(np.count_nonzero(data.terminated | data.truncated))

    # ------------------------------------------------------------------ acting
    def _episode(self, explore: bool) -> Episode:
        return self.actor.episode(explore, int(self.counters["env_steps"]))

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
            check_losses(info, int(self.counters["updates"]))  # a NaN stops the run before it is checkpointed
        return info

    def evaluate(self) -> dict[str, float]:
        """Deterministic policy, ground truth success at the end of each episode (sim); not stored."""
        return eval_summary(self.eval_episodes(self.cfg.eval_episodes))

    def eval_episodes(self, n: int) -> list[Episode]:
        results = []
        for i in range(n):
            if not self.resetter.for_eval(seed=EVAL_SEED_BASE + i):
                continue
            results.append(self._episode(explore=False))
        return results

    def _next_training_episode(self) -> Episode | None:
        """Local: reset, then one exploring episode (None if the reset failed). Learner: the actor's next
        training episode (an evaluation round it did not count on is logged on the way)."""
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
            if self._pending is not None:  # the training episode that ended the last evaluation round
                episode, self._pending = self._pending, None
                return episode
            episode, is_eval = self.remote.next_episode(timeout=self.cfg.transport.timeout_s)
            if not is_eval:
                return episode
            self._log_eval(self._remote_eval_round([episode]))  # a round this side did not count on

    def _remote_eval_round(self, results: list[Episode]) -> dict[str, float]:
        """The actor's evaluation round, due now (the actor keeps the same schedule): its evaluation episodes come
        before its next training episode, which ends the round and is kept for the loop. After the last training
        episode the round ends with `eval_episodes` episodes, or when the actor disconnects (failed resets)."""
        tc, last = self.cfg.transport, self.counters["env_steps"] >= self.cfg.total_env_steps
        deadline = time.monotonic() + tc.timeout_s
        while len(results) < self.cfg.eval_episodes:
            try:
                episode, is_eval = self.remote.next_episode(timeout=0.5)
            except TimeoutError:
                if last and not self.remote.actor_connected():
                    break
                if time.monotonic() > deadline:
                    raise
                continue
            if not is_eval:
                self._pending = episode
                break
            results.append(episode)
        return eval_summary(results)

    def _log_eval(self, row: dict[str, float]) -> None:
        c = self.counters
        row = {"env_steps": int(c["env_steps"]), "wall_s": round(time.perf_counter() - self._t_start, 2),
               "episodes": c["episodes"], **row}
        self.metrics.log_eval(row)
        self._bar.set_postfix(success=f"{row['success_rate']:.2f}")
        kill_point("eval.logged")  # the row is on disk, its checkpoint is not yet
        self._checkpoint()

    def _checkpoint(self) -> None:
        sim_rng = self._sim_rng()
        state = {"learner": self.learner.state_dict(), "rng": rng_state(self.rng),
                 "generator": self.generator.get_state(), "reward": self.reward.state_dict(),
                 "robot_rng": json.loads(json.dumps(sim_rng.bit_generator.state)) if sim_rng is not None else None}
        pretrained = {"policy": self.policy, **self.reward.pretrained()}
        self.replay.writer.flush()
        save_checkpoint(self.out, int(self.counters["env_steps"]), pretrained, state, dict(self.counters))
        prune_checkpoints(self.out, self.cfg.keep_checkpoints)

    def run(self) -> list[dict[str, float]]:
        cfg, c = self.cfg, self.counters
        self._t_start = time.perf_counter() - float(c["wall_s"])
        self._bar = progress_bar(total=cfg.total_env_steps, initial=int(c["env_steps"]), desc=f"reboot-train {cfg.task}",
                         unit="step", dynamic_ncols=True)
        failed = True
        try:
            if self.remote is None and c["env_steps"] >= c["next_eval"]:  # due before the kill, never logged
                c["next_eval"] += cfg.eval_every
                self._log_eval(self.evaluate())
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
                if c["env_steps"] >= c["next_eval"]:  # learner: the actor evaluates now, on the same schedule
                    c["next_eval"] += cfg.eval_every
                    self._log_eval(self.evaluate() if self.remote is None else self._remote_eval_round([]))
                elif c["episodes"] % cfg.checkpoint_every_episodes == 0:
                    self._checkpoint()
            c["wall_s"] = time.perf_counter() - self._t_start
            self._checkpoint()
            self._finish()
            failed = False
        except OSError as exc:  # a full disk anywhere (eval.csv, TensorBoard, a card) is named with the folder
            if no_space_in(exc) and not isinstance(exc, NoSpaceError):
                raise NoSpaceError(self.out, "training", kept="every saved episode and the earlier checkpoints are "
                                   "intact", rerun="rerun the same command with --resume=true") from exc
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
            plot_curves({self.cfg.task: read_eval_csv(self.out / "eval.csv")}, self.out / "learning_curve.png",
                        title=f"{self.cfg.task} (seed {self.cfg.seed})")
        self.metrics.close()

    def _close_writer_after_error(self) -> None:
        replay = getattr(self, "replay", None)
        if replay is None:
            return
        try:
            replay.writer.close()
        except Exception:  # noqa: BLE001 (the original error is the one to see; the dataset repairs on reopen)
            logger.exception("closing the replay dataset after an error failed; it is repaired on the next open")

    def _close_io(self) -> None:
        """Release the learner's port, the robot and the run folder (idempotent; every exit path calls it)."""
        self._lock.release()
        remote, self.remote = self.remote, None
        if remote is not None:
            remote.close()
        robot, self.robot = self.robot, None
        if robot is not None:
            try:
                robot.disconnect()
            except Exception:  # noqa: BLE001
                logger.exception("disconnecting the robot failed")


def run_actor(cfg: RebootTrainConfig) -> int:
    """The robot side of a two-process run: resets, in-hand episodes with the latest weights from the learner,
    evaluation rounds every `eval_every` steps; every episode is streamed to the learner. Returns env steps."""
    from reboot_lerobot.loop.preflight import check_before_start
    from reboot_lerobot.loop.remote import ActorEndpoint
    from reboot_lerobot.loop.transport_auth import load_token

    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    rng = np.random.default_rng(cfg.seed + 7919)  # the actor's own stream: exploration noise, random warm-up
    generator = torch_generator(cfg.seed, "actor-exploration", cfg.policy.device)
    token = load_token(cfg.transport.token_file)  # before the robot connects
    check_before_start(cfg)
    drop_detector = load_drop_detector(cfg)
    policy = build_policy(cfg, robot_image_size(cfg))
    robot = make_robot_from_config(cfg.robot)
    robot.connect()
    try:
        resetter = make_resetter(cfg, robot, rng)
        endpoint = ActorEndpoint(cfg.transport.host, cfg.transport.port, token)
    except BaseException:
        robot.disconnect()
        raise
    actor = InHandActor(cfg, robot, policy_act(policy, cfg.policy.device, rng, generator), drop_detector)
    steps, next_eval, rejected = 0, cfg.eval_every, 0

    try:
        with progress_bar(total=cfg.total_env_steps, desc=f"reboot-train actor {cfg.task}", unit="step") as bar:
            while steps < cfg.total_env_steps:
                weights = endpoint.latest_weights()
                if weights is not None:
                    policy.load_state_dict(weights)
                if not resetter().success:
                    continue
                ep = actor.episode(explore=True, env_steps=steps)
                if not endpoint.send_episode(ep):  # the learner counts only what it took: same eval schedule
                    rejected += 1
                    if rejected >= 10:
                        raise RuntimeError("the learner rejected 10 episodes in a row (its log says why); are "
                                           "both sides started with the same config?")
                    continue
                rejected = 0
                steps += ep.num_steps
                bar.update(ep.num_steps)
                if steps >= next_eval:
                    next_eval += cfg.eval_every
                    for i in range(cfg.eval_episodes):
                        if resetter.for_eval(seed=EVAL_SEED_BASE + i):
                            endpoint.send_episode(actor.episode(explore=False, env_steps=steps), is_eval=True)
    finally:
        endpoint.close()
        robot.disconnect()
    return steps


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
