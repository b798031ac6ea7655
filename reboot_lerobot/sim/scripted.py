"""Scripted experts for sim (they read the object's true pose, so sim only): a pusher for Reposition-v0 and an
in-hand rotation gait.

The pick-up expert for reset demonstrations lives in `reboot_lerobot.teleop.scripted_expert` (it stands in for
the person with the SpaceMouse). Actions are the robot's 19-D order: 16 joint targets then the wrist position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from reboot_lerobot.sim.simulator import CRADLE, JOINT_LOWER, JOINT_UPPER, HandSimulator
from reboot_lerobot.tasks import SUCCESS_TOL_DEG, goal_angle_deg

# Fingers straight down from the palm (MCP at 90 degrees), a rigid row that sweeps the object (FINGER_JOINTS
# order).
CLAW_DOWN = np.array([0.0, 1.57, 0.0, 0.0] * 3 + [1.57, 0.0, 0.0, 0.0])


class ScriptedPush:
    """Pushes the object back to the table centre with the row of straight fingers (the Reposition-v0 expert).

    Raise, place the finger row behind the object (on the side away from the centre), lower it to just above
    the table, sweep it toward the centre, then lift clear. Closed loop on the object's position while
    sweeping.
    """

    # the finger row's position relative to the wrist (world xy, palm down)
    FINGER_ROW = np.array([0.069, 0.0])
    # finger row this far behind the object centre when lowered (clear of it in any direction)
    STAND_OFF = 0.13
    # finger row this far behind the object centre at the end of the sweep (object radius + finger)
    CONTACT = 0.06
    PUSH_Z, SAFE_Z = 0.15, 0.24
    SWEEP_STEP = 0.025  # m per control step while sweeping

    def __init__(self, sim: HandSimulator, centre: np.ndarray | None = None):
        self.sim = sim
        self.centre = np.zeros(2) if centre is None else np.asarray(centre, dtype=np.float64)[:2]
        pos, _ = sim.object_pose()
        self.dir = self._unit(self.centre - pos[:2])
        self.phase, self.t_phase = "place", 0
        self.row = pos[:2] - self.dir * self.STAND_OFF

    @staticmethod
    def _unit(v: np.ndarray) -> np.ndarray:
        n = float(np.linalg.norm(v))
        return v / n if n > 1e-6 else np.array([1.0, 0.0])

    def action(self, t: int) -> np.ndarray:
        del t  # closed loop: the phase machine decides
        pos, _ = self.sim.object_pose()
        self.t_phase += 1
        z = self.SAFE_Z
        if self.phase == "place":
            if self.t_phase >= 9:
                self.phase, self.t_phase = "lower", 0
        elif self.phase == "lower":
            z = self.PUSH_Z
            if self.t_phase >= 4:
                self.phase, self.t_phase = "sweep", 0
        elif self.phase == "sweep":
            z = self.PUSH_Z
            goal_row = self.centre - self.dir * self.CONTACT
            step = goal_row - self.row
            n = float(np.linalg.norm(step))
            self.row = goal_row if n <= self.SWEEP_STEP else self.row + step / n * self.SWEEP_STEP
            if n <= 1e-3 or self.t_phase >= 20:
                self.phase, self.t_phase = "retreat", 0
        else:  # retreat: back off and lift, then stay clear
            self.row = self.row - self.dir * (0.01 if self.t_phase <= 3 else 0.0)
            z = self.PUSH_Z + 0.03 * self.t_phase if self.t_phase <= 3 else self.SAFE_Z
        del pos
        wrist = np.array([*(self.row - self.FINGER_ROW), z])
        return np.concatenate([CLAW_DOWN * np.array([1, 1, 1, 1] * 3 + [0, 0, 0, 0]), wrist])


@dataclass
class RotationGait:
    """A periodic finger gait that turns an object resting in the palm about the vertical (open loop).

    Joint targets q(t) = centre + amplitude * sin(2 pi t / period + phase), FINGER_JOINTS order, 10 Hz steps.
    """

    centre: np.ndarray
    amplitude: np.ndarray
    phase: np.ndarray
    period: int

    def targets(self, t: int) -> np.ndarray:
        return np.clip(self.centre + self.amplitude * np.sin(2 * math.pi * t / self.period + self.phase),
                       JOINT_LOWER, JOINT_UPPER)

    def to_json(self) -> dict:
        return {
            "centre": self.centre.tolist(),
            "amplitude": self.amplitude.tolist(),
            "phase": self.phase.tolist(),
            "period": int(self.period),
        }

    @classmethod
    def from_json(cls, d: dict) -> RotationGait:
        return cls(
            np.asarray(d["centre"]), np.asarray(d["amplitude"]), np.asarray(d["phase"]), int(d["period"])
        )


def _yaw_turned(sim: HandSimulator, gait: RotationGait, seed: int, steps: int) -> tuple[float, bool]:
    """Signed yaw (rad) the gait turns the object through in `steps` from an in-palm start, and whether it
    fell."""
    sim.reset_in_palm(np.random.default_rng(seed))
    prev, total = _yaw(sim.object_pose()[1]), 0.0
    for t in range(steps):
        sim.set_joint_targets(gait.targets(t))
        sim.step()
        y = _yaw(sim.object_pose()[1])
        total += (y - prev + math.pi) % (2 * math.pi) - math.pi
        prev = y
        if sim.object_dropped():
            return total, True
    return total, False


def _yaw(quat_wxyz: np.ndarray) -> float:
    w, x, y, z = quat_wxyz
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def search_rotation_gait(object_name: str = "three_prong", seed: int = 0, candidates: int = 250,
                         refine_rounds: int = 25, steps: int = 40) -> tuple[RotationGait, dict[str, float]]:
    """Random search, then hill climbing, for the gait that turns the object most consistently one way.

    Why a search: no hand-designed gait comes with the sim's authored hand, and the in-hand experiments need a
    prior that holds valve-turning (the paper's prior is a trained task's replay). Score = |mean turn| - std/2
    - drops/5 over a few in-palm starts; deterministic for a given `seed`. About 4 minutes on one core.
    """
    sim = HandSimulator(object_name, render=False)
    rng = np.random.default_rng(seed)
    half = (JOINT_UPPER - JOINT_LOWER) / 2

    def score(gait: RotationGait, starts: range) -> tuple[float, float, float, int]:
        runs = [_yaw_turned(sim, gait, s, steps) for s in starts]
        turn = np.array([r for r, _ in runs])
        drops = sum(d for _, d in runs)
        return abs(turn.mean()) - 0.5 * turn.std() - 0.2 * drops, float(turn.mean()), float(turn.std()), drops

    try:
        found = []
        for _ in range(candidates):
            gait = RotationGait(np.clip(CRADLE + rng.normal(0, 0.3, 16) * half, JOINT_LOWER, JOINT_UPPER),
                                rng.uniform(0, 0.6, 16) * half, rng.uniform(0, 2 * math.pi, 16),
                                int(rng.choice([3, 4, 5, 6, 8])))
            found.append((score(gait, range(3))[0], gait))
        found.sort(key=lambda f: -f[0])
        refine = range(10, 14)
        pool = [(score(g, refine), g) for _, g in found[:4]]
        for _ in range(refine_rounds):
            for k, ((s, *_), g) in enumerate(pool):
                cand = RotationGait(
                    np.clip(g.centre + rng.normal(0, 0.08, 16) * half, JOINT_LOWER, JOINT_UPPER),
                    np.clip(g.amplitude + rng.normal(0, 0.05, 16) * half, 0, half),
                    g.phase + rng.normal(0, 0.3, 16),
                    g.period,
                )
                sc = score(cand, refine)
                if sc[0] > s:
                    pool[k] = (sc, cand)
        (best, mean, std, drops), gait = max(pool, key=lambda p: p[0][0])
    finally:
        sim.close()
    return gait, {
        "score": float(best),
        "turn_deg_mean": math.degrees(mean),
        "turn_deg_std": math.degrees(std),
        "drops": int(drops),
        "steps": steps,
    }


class ScriptedRotate:
    """Turns the object with a `RotationGait` until an axis is within `tol_deg` of the task's goal, then holds
    the gait's centre posture (closed loop on the object's true orientation, so sim only). The in-hand
    stand-in for a trained task's behaviour, as `ScriptedPush` is on Reposition."""

    def __init__(self, gait: RotationGait, task: str, tol_deg: float = SUCCESS_TOL_DEG):
        self.gait, self.task, self.tol_deg = gait, task, tol_deg

    def action(self, object_quat_wxyz: np.ndarray, t: int) -> np.ndarray:
        if goal_angle_deg(self.task, object_quat_wxyz) <= self.tol_deg:
            return self.gait.centre.copy()
        return self.gait.targets(t)
