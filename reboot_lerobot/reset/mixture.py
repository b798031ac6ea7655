"""The runtime reset mixture of the paper and the runner that drives a reset policy until the object is ready.

Two BC policies behave differently because they saw different data, so a state where one gets stuck rarely
traps the other: each reset draws the multi-object policy with p=0.8 and the current-object one with p=0.2.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

logger = logging.getLogger(__name__)

MULTI_OBJECT = "multi_object"
SINGLE_OBJECT = "single_object"


class ResetPolicy(Protocol):
    """What the runner needs from a reset policy: a per-episode reset and robot observation -> robot
    action."""

    def reset(self) -> None: ...

    def act(self, observation: dict[str, Any]) -> dict[str, float]: ...


class ResetMixture:
    """Draws which reset policy runs next: `multi` with probability `p_multi`, else `single` (seeded)."""

    def __init__(self, multi: ResetPolicy, single: ResetPolicy | None, p_multi: float = 0.8,
                 seed: int | None = None):
        if not 0.0 <= p_multi <= 1.0:
            raise ValueError(f"p_multi={p_multi} must be a probability in [0, 1]")
        if single is None and p_multi < 1.0:
            raise ValueError("a single-object reset policy is needed unless p_multi=1.0")
        self.policies = {MULTI_OBJECT: multi, SINGLE_OBJECT: single}
        self.p_multi = p_multi
        self.rng = np.random.default_rng(seed)

    def choose(self) -> tuple[str, ResetPolicy]:
        name = MULTI_OBJECT if self.rng.random() < self.p_multi else SINGLE_OBJECT
        return name, self.policies[name]


@dataclass
class ResetResult:
    success: bool
    attempts: int
    steps: int
    policies: list[str] = field(default_factory=list)  # the policy drawn for each attempt


@dataclass
class ResetRunner:
    """Runs reset attempts on a robot until `is_ready()` holds (the training loop calls `run()` per episode).

    `before_attempt(robot)` prepares each attempt (e.g. the sim raises the hand and opens the fingers; the
    real setup may do nothing); `after_step(obs)` lets callers record frames. Every attempt draws its policy
    afresh from the mixture, so a stuck policy gets replaced on the retry.
    """

    robot: Any
    mixture: ResetMixture
    is_ready: Callable[[], bool]
    max_steps: int = 150
    max_attempts: int = 3
    before_attempt: Callable[[Any], None] | None = None
    after_step: Callable[[dict[str, Any]], None] | None = None
    failures: int = 0  # resets that exhausted every attempt
    successes: int = 0
    attempts_by_policy: Counter = field(default_factory=Counter)
    successes_by_policy: Counter = field(default_factory=Counter)

    def __post_init__(self) -> None:
        if self.max_steps < 1 or self.max_attempts < 1:
            raise ValueError("ResetRunner: max_steps and max_attempts must be >= 1")

    def run_attempt(self, name: str, policy: ResetPolicy) -> tuple[bool, int]:
        if self.before_attempt is not None:
            self.before_attempt(self.robot)
        policy.reset()
        for t in range(1, self.max_steps + 1):
            obs = self.robot.get_observation()
            self.robot.send_action(policy.act(obs))
            if self.after_step is not None:
                self.after_step(obs)
            if self.is_ready():
                return True, t
        return False, self.max_steps

    def run(self) -> ResetResult:
        result = ResetResult(success=False, attempts=0, steps=0)
        for _ in range(self.max_attempts):
            name, policy = self.mixture.choose()
            ok, steps = self.run_attempt(name, policy)
            result.attempts += 1
            result.steps += steps
            result.policies.append(name)
            self.attempts_by_policy[name] += 1
            if ok:
                self.successes_by_policy[name] += 1
                self.successes += 1
                result.success = True
                return result
            logger.info(
                "reset attempt %d with the %s policy failed after %d steps", result.attempts, name, steps
            )
        self.failures += 1
        return result
