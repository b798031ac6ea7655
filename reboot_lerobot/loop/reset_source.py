"""How the loop gets the object back into the hand between in-hand episodes.

`policy`: the paper's behaviour-cloned pick-up policies, drawn 80/20 per attempt, retried; in sim the set-up's
scripted hand-over (`go_to_ready`) then turns the palm up. `scripted`: the sim's pick-up expert instead of BC.
`oracle` (sim only): the simulator puts the object in the palm, to study the in-hand learner alone on a CPU.
Evaluation episodes start from seeded placements in sim, so every run is evaluated on the same start states.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from reboot_lerobot.loop.config import ResetConfig
from reboot_lerobot.reset.mixture import ResetMixture, ResetResult, ResetRunner


class ResetSource(Protocol):
    """What the loop asks of a reset: `source()` before each training episode, `source.for_eval(seed)` before
    each evaluation episode (True: the object is in the hand, start the episode)."""

    def __call__(self) -> ResetResult: ...

    def for_eval(self, seed: int) -> bool: ...


class Resetter:
    """`resetter()` -> ResetResult for training episodes; `resetter.for_eval(seed)` -> ready or not. The BC
    reset policies are loaded onto `device` (the in-hand policy's)."""

    def __init__(self, reset: ResetConfig, robot, rng: np.random.Generator, device: str):
        self.reset_cfg = reset
        self.robot = robot
        self.rng = rng
        self.device = device
        self.sim = getattr(robot, "simulator", None)
        if reset.mode in ("oracle", "scripted") and self.sim is None:
            raise ValueError(
                f"reset.mode={reset.mode} needs the simulator; on the real hand use reset.mode=policy"
            )
        self.runner = self._make_runner() if reset.mode != "oracle" else None

    def _make_runner(self) -> ResetRunner:
        rc = self.reset_cfg
        if rc.mode == "scripted":
            from reboot_lerobot.teleop.scripted_expert import ScriptedPickupPolicy

            multi, single, p_multi = ScriptedPickupPolicy(self.robot), None, 1.0
        else:
            from reboot_lerobot.reset.policy import load_reset_policy

            multi = load_reset_policy(rc.multi_object_policy, device=self.device)
            single = (load_reset_policy(rc.single_object_policy, device=self.device)
                      if rc.single_object_policy else None)
            p_multi = rc.p_multi if single is not None else 1.0
        mixture = ResetMixture(multi, single, p_multi=p_multi, seed=int(self.rng.integers(2**31)))
        if self.sim is not None:
            return ResetRunner(
                self.robot,
                mixture,
                is_ready=self.sim.ready_to_manipulate,
                max_steps=rc.max_steps,
                max_attempts=rc.max_attempts,
                before_attempt=lambda r: r.reset("table"),
            )
        # Real hand: no ground truth of "ready"; each attempt runs its full length and in-hand training
        # starts.
        return ResetRunner(
            self.robot, mixture, is_ready=lambda: False, max_steps=rc.max_steps, max_attempts=1
        )

    def __call__(self) -> ResetResult:
        if self.runner is None:
            self.robot.reset("palm")
            return ResetResult(success=True, attempts=1, steps=0, policies=["oracle"])
        result = self.runner.run()
        if self.sim is None:  # the real set-up: the attempt ran; the hand holds what it picked up
            result.success = True
            return result
        if result.success and not self.sim.go_to_ready():
            result.success = False  # lost during the hand-over: counts as a failed reset
        return result

    def for_eval(self, seed: int) -> bool:
        if self.sim is not None:
            self.sim.reset_in_palm(np.random.default_rng(seed))
            return True
        return self().success


def make_resetter(reset: ResetConfig, robot, rng: np.random.Generator, device: str) -> Resetter:
    """The reset `reset.mode` selects, on `robot`; its mixture is seeded from `rng`."""
    return Resetter(reset, robot, rng, device)
