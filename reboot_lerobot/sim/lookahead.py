"""A sampling lookahead controller for the in-hand tasks: proof that a task is solvable within a horizon.

Each control step it tries `candidates` joint-target vectors on copies of the simulator's state (the current
targets, perturbations of the last choice, uniform random targets), simulates each for `lookahead` control
steps, and commits to the one that leaves the object nearest the goal without dropping it. It reads the
privileged state and the simulator's future, so it is no policy a robot could run; it measures what the hand,
the object and the horizon allow, the way a trajectory optimiser would, so that an experiment's horizon and
success threshold are chosen from what is physically achievable (docs/results/skill_solvability).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from reboot_lerobot.checks import require
from reboot_lerobot.sim.simulator import JOINT_LOWER, JOINT_UPPER, HandSimulator
from reboot_lerobot.tasks import goal_angle_deg

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


@dataclass
class LookaheadParams:
    candidates: int = 16
    lookahead: int = 1  # control steps each candidate is held and simulated
    # of the candidates, the share that perturb the last choice (the rest are uniform)
    perturb_share: float = 0.5
    perturb_sigma: float = 0.25  # rad
    drop_penalty_deg: float = 1000.0
    # Once holding the current targets keeps the object this near the goal, hold without searching (the search
    # only has to move the object; holding it is the cradle's job, and this makes a held goal cheap to
    # simulate).
    settle_deg: float = 2.0
    # Relative control's authority (rad): every candidate within this of the joints' present positions, as a
    # policy with `--learner.joint_step_rad` acts; None: any joint target.
    max_step_rad: float | None = None

    def __post_init__(self) -> None:
        require(
            self.candidates >= 2, "candidates", self.candidates, ">= 2 (the current targets and one more)"
        )
        require(self.lookahead >= 1, "lookahead", self.lookahead, ">= 1 control step")
        require(0.0 <= self.perturb_share <= 1.0, "perturb_share", self.perturb_share, "in [0, 1]")
        require(self.perturb_sigma >= 0.0, "perturb_sigma", self.perturb_sigma, ">= 0 rad")
        if self.max_step_rad is not None:
            require(self.max_step_rad > 0.0, "max_step_rad", self.max_step_rad, "> 0 rad (or None)")


class LookaheadController:
    """`act()` returns the next 16 joint targets for `sim`'s current state (the simulator is left as it
    was)."""

    def __init__(self, sim: HandSimulator, task: str, params: LookaheadParams | None = None, seed: int = 0):
        self.sim, self.task, self.p = sim, task, params or LookaheadParams()
        self.rng = np.random.default_rng(seed)
        self._state = np.empty(mujoco.mj_stateSize(sim.model, _STATE))
        self._last: np.ndarray | None = None

    def reset(self) -> None:
        self._last = None

    def _score(self, q: np.ndarray) -> float:
        sim = self.sim
        mujoco.mj_setState(sim.model, sim.data, self._state, _STATE)
        sim.set_joint_targets(q)
        for _ in range(self.p.lookahead):
            sim.step()
            if sim.object_dropped():
                return self.p.drop_penalty_deg
        return goal_angle_deg(self.task, sim.object_pose()[1])

    def _candidates(self) -> np.ndarray:
        p, current = self.p, self.sim.data.ctrl.copy()
        base = current if self._last is None else self._last
        n_perturb = int(round((p.candidates - 1) * p.perturb_share))
        perturbed = base + self.rng.normal(0.0, p.perturb_sigma, (n_perturb, current.size))
        uniform = self.rng.uniform(JOINT_LOWER, JOINT_UPPER, (p.candidates - 1 - n_perturb, current.size))
        cands = np.vstack([current[None], perturbed, uniform])
        if p.max_step_rad is not None:
            present = self.sim.joint_positions()
            cands = np.clip(cands, present - p.max_step_rad, present + p.max_step_rad)
        return np.clip(cands, JOINT_LOWER, JOINT_UPPER)

    def act(self) -> np.ndarray:
        sim = self.sim
        mujoco.mj_getState(sim.model, sim.data, self._state, _STATE)
        cands = self._candidates()
        try:
            hold = self._score(cands[0])
            if hold <= self.p.settle_deg:
                self._last = cands[0]
                return self._last.copy()
            scores = np.array([hold, *(self._score(q) for q in cands[1:])])
        finally:
            mujoco.mj_setState(sim.model, sim.data, self._state, _STATE)
            mujoco.mj_forward(sim.model, sim.data)
        self._last = cands[int(np.argmin(scores))]
        return self._last.copy()
