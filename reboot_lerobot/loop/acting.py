"""Where the loop's episodes come from: the robot here (`Acting`), or an actor process over gRPC
(`RemoteActing`).

`Acting` is the robot side of one step of Algorithm 1 (reset, retried and counted; one exploring in-hand
episode; an evaluation round from the fixed evaluation starts). The local trainer and the remote actor both
run it, so the two roles cannot drift apart. The learner runs no robot: `RemoteActing` answers the same
questions with the episodes the actor streams. The trainer picks one of the two once, where it is built
(`EpisodeSource`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from typing import Any, Protocol

import numpy as np
import torch

from reboot_lerobot.loop.actor import InHandActor
from reboot_lerobot.loop.config import ResetConfig, TransportConfig
from reboot_lerobot.loop.episode import Episode
from reboot_lerobot.loop.reset_source import ResetSource
from reboot_lerobot.seeding import continued_seed
from reboot_lerobot.tasks import EVAL_SEED_BASE

logger = logging.getLogger(__name__)

# Called with the episodes of an evaluation round the learner did not ask for (the actor's schedule ran
# ahead).
LogRound = Callable[[list[Episode]], None]


class EpisodeSource(Protocol):
    """What the learning loop asks of the side that acts."""

    # Whether an evaluation that was due when the run was killed is run at once on resume (the acting side
    # evaluates on the learner's schedule); a remote actor restarts its own schedule, so it is not.
    catches_up_missed_eval: bool

    def training_episode(self, env_steps: int, counters: dict[str, Any],
                         log_round: LogRound) -> Episode | None:
        """The next exploring episode, or None when the reset before it failed (nothing to learn from)."""

    def evaluation(self, env_steps: int) -> list[Episode]:
        """One evaluation round, due now."""

    def publish(self, policy: torch.nn.Module) -> None:
        """The weights after an update, for whoever acts."""

    def robot_rng(self) -> np.random.Generator | None:
        """The simulator's own random stream (checkpointed with the run's); None without a simulator here."""

    def continue_streams(self, seed: int, done: int) -> None:
        """Re-seed the acting side's own random streams from (seed, episodes on disk), as the trainer's."""


class Acting:
    """Reset, one in-hand episode, an evaluation round, on the robot `actor` drives (the local trainer and the
    remote actor)."""

    catches_up_missed_eval = True

    def __init__(self, actor: InHandActor, resetter: ResetSource, reset: ResetConfig, eval_episodes: int):
        self.actor = actor
        self.resetter = resetter
        self.reset_cfg = reset
        self.eval_episodes_per_round = eval_episodes
        self.failed_in_a_row = 0

    def training_episode(self, env_steps: int, counters: dict[str, Any],
                         log_round: LogRound | None = None) -> Episode | None:
        """Reset (counted in `counters`), then one exploring episode. Resets failing every attempt
        `reset.max_consecutive_failures` times in a row stop the run with the fix named."""
        result = self.resetter()
        counters["reset_attempts"] += result.attempts
        if not result.success:
            counters["reset_failures"] += 1
            self.failed_in_a_row += 1
            rc = self.reset_cfg
            if self.failed_in_a_row >= rc.max_consecutive_failures:
                raise RuntimeError(
                    f"{self.failed_in_a_row} resets in a row failed all {rc.max_attempts} attempts; check "
                    f"the reset policies with reboot-eval-reset, train them longer (reboot-train-reset "
                    f"--steps), or raise --reset.max_consecutive_failures")
            logger.warning("reset failed after %d attempts; trying again", rc.max_attempts)
            return None
        self.failed_in_a_row = 0
        return self.actor.episode(True, env_steps)

    def eval_episodes(self, n: int, env_steps: int) -> Iterator[Episode]:
        """Deterministic episodes from evaluation starts EVAL_SEED_BASE + i (a start whose reset fails is
        skipped), each yielded as it ends so that a remote actor can send it at once."""
        for i in range(n):
            if self.resetter.for_eval(seed=EVAL_SEED_BASE + i):
                yield self.actor.episode(False, env_steps)

    def evaluation(self, env_steps: int) -> list[Episode]:
        return list(self.eval_episodes(self.eval_episodes_per_round, env_steps))

    def publish(self, policy: torch.nn.Module) -> None:
        """Nothing to send: this side acts with the learner's own policy object."""

    def robot_rng(self) -> np.random.Generator | None:
        """The simulator's own generator (object placements of oracle and scripted resets); None on the real
        hand."""
        return getattr(getattr(self.actor.robot, "simulator", None), "rng", None)

    def continue_streams(self, seed: int, done: int) -> None:
        sim_rng = self.robot_rng()
        if sim_rng is not None:
            sim_rng.bit_generator.state = np.random.default_rng(
                continued_seed(seed, done, "robot")).bit_generator.state
        mixture = getattr(getattr(self.resetter, "runner", None), "mixture", None)
        if mixture is not None:
            mixture.rng = np.random.default_rng(continued_seed(seed, done, "reset-mixture"))


class RemoteActing:
    """The learner's episodes: those the actor streams to `endpoint` (`remote.LearnerEndpoint`), whose resets
    and evaluation schedule are the actor's own (the same config on both sides keeps the two schedules
    equal)."""

    catches_up_missed_eval = False

    def __init__(self, endpoint, transport: TransportConfig, eval_episodes: int, total_env_steps: int):
        self.endpoint = endpoint
        self.transport = transport
        self.eval_episodes_per_round = eval_episodes
        self.total_env_steps = total_env_steps
        self._pending: Episode | None = None  # a training episode that arrived to end an evaluation round

    def training_episode(self, env_steps: int, counters: dict[str, Any], log_round: LogRound) -> Episode:
        """The actor's next training episode; an evaluation round it ran that this side did not count on is
        handed to `log_round` on the way."""
        while True:
            if self._pending is not None:  # the training episode that ended the last evaluation round
                episode, self._pending = self._pending, None
                return episode
            episode, is_eval = self.endpoint.next_episode(timeout=self.transport.timeout_s)
            if not is_eval:
                return episode
            log_round(self._round([episode], env_steps))

    def evaluation(self, env_steps: int) -> list[Episode]:
        return self._round([], env_steps)

    def _round(self, results: list[Episode], env_steps: int) -> list[Episode]:
        """The actor's evaluation round, due now (the actor keeps the same schedule): its evaluation episodes
        come before its next training episode, which ends the round and is kept for the loop. After the last
        training episode the round ends with `eval_episodes` episodes, or when the actor disconnects (failed
        resets)."""
        last = env_steps >= self.total_env_steps
        deadline = time.monotonic() + self.transport.timeout_s
        while len(results) < self.eval_episodes_per_round:
            try:
                episode, is_eval = self.endpoint.next_episode(timeout=0.5)
            except TimeoutError:
                if last and not self.endpoint.actor_connected():
                    break
                if time.monotonic() > deadline:
                    raise
                continue
            if not is_eval:
                self._pending = episode
                break
            results.append(episode)
        return results

    def publish(self, policy: torch.nn.Module) -> None:
        self.endpoint.publish(policy.state_dict())

    def robot_rng(self) -> None:
        return None

    def continue_streams(self, seed: int, done: int) -> None:
        """The actor's streams are its own."""
