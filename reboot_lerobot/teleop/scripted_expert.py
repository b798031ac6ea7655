"""Scripted pick-up expert for the simulator: stands in for the SpaceMouse operator so reset demos can be made
without a device.

It reads the object's true position (privileged, sim only), hovers over it, lowers the palm-down hand until
the fingertips and the thumb tip reach the table on either side of the object, then closes them toward each
other along the table surface (tip positions solved by a small inverse-kinematics table, so the tips slide
under the object's edges instead of pressing it down), squeezes, and lifts to the raised reset pose. Its
actions are absolute 19-D robot actions (16 joint targets then the wrist target), like the SpaceMouse's, so
the demos it records train the same policies.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from reboot_lerobot.hand.features import FINGER_JOINTS, NUM_JOINTS
from reboot_lerobot.sim.simulator import (
    JOINT_LOWER,
    JOINT_UPPER,
    PALM_DOWN,
    WRIST_LOWER,
    WRIST_RAISED,
    WRIST_UPPER,
    HandSimulator,
)

_FINGER_IDX = {"mcp": [1, 5, 9], "pip": [2, 6, 10], "dip": [3, 7, 11]}
_TH = {"mcp": 12, "adb": 13, "pip": 14, "dip": 15}


@dataclass
class ExpertParams:
    """Grasp geometry, in metres relative to the wrist (palm down, world axes)."""

    depth: float = 0.09  # tips this far below the wrist while closing = at table height
    tip_clearance: float = 0.002
    centre_x: float = 0.01  # where the object sits between the tips (wrist x = object x - centre_x)
    centre_y: float = 0.02
    gap_open: float = 0.17  # tip-to-tip distance before closing
    gap_closed: float = -0.01  # commanded past contact, so the servos squeeze
    dip_ratio: float = 0.5  # DIP = ratio * PIP (a coupled finger, as a person curls it)
    hover_z: float = 0.17
    close_steps: int = 6
    squeeze_steps: int = 2
    lift_rate: float = 0.015
    lift_slow_z: float = 0.04
    lift_z: float = float(WRIST_RAISED[2])
    hold_depth: float = 0.06  # once off the table the tips draw the object up toward the palm
    arrive_tol: float = 0.006
    max_phase_steps: int = 25
    noise_xy: float = 0.0  # std of a per-episode grasp-point error (m), for demo diversity


class _TipTable:
    """Fingertip and thumb-tip positions over a grid of joint angles (palm down, wrist at the origin)."""

    def __init__(self, model: mujoco.MjModel, qpos0: np.ndarray, hand_qpos: int, dip_ratio: float):
        d = mujoco.MjData(model)
        adr = np.array([model.joint(j).qposadr[0] for j in FINGER_JOINTS])
        mf, th = model.site("mf_tip").id, model.site("th_tip").id

        def tips(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            d.qpos[:] = qpos0
            d.qpos[hand_qpos : hand_qpos + 3] = 0.0
            d.qpos[hand_qpos + 3 : hand_qpos + 7] = PALM_DOWN
            d.qpos[adr] = q
            mujoco.mj_kinematics(model, d)
            return d.site_xpos[mf].copy(), d.site_xpos[th].copy()

        fq, fp, tq, tp = [], [], [], []
        for mcp in np.linspace(0.2, 1.57, 28):
            for pip in np.linspace(0.0, 1.75, 28):
                q = np.zeros(NUM_JOINTS)
                q[_FINGER_IDX["mcp"]], q[_FINGER_IDX["pip"]], q[_FINGER_IDX["dip"]] = (
                    mcp,
                    pip,
                    dip_ratio * pip,
                )
                fq.append(q[:12].copy())
                fp.append(tips(q)[0])
        for mcp in np.linspace(0.4, 1.57, 14):
            for adb in np.linspace(-0.6, 0.6, 13):
                for pip in np.linspace(0.0, 1.75, 14):
                    q = np.zeros(NUM_JOINTS)
                    q[[_TH["mcp"], _TH["adb"], _TH["pip"], _TH["dip"]]] = mcp, adb, pip, dip_ratio * pip
                    tq.append(q[12:].copy())
                    tp.append(tips(q)[1])
        self.fq, self.fp = np.array(fq), np.array(fp)
        self.tq, self.tp = np.array(tq), np.array(tp)

    def pose(self, finger_tip: np.ndarray, thumb_tip: np.ndarray) -> np.ndarray:
        """Joint targets whose fingertips / thumb tip come closest to the given points (wrist frame)."""
        fi = int(np.argmin(np.sum((self.fp[:, [0, 2]] - finger_tip[[0, 2]]) ** 2, axis=1)))
        ti = int(np.argmin(np.sum((self.tp - thumb_tip) ** 2, axis=1)))
        return np.clip(np.concatenate([self.fq[fi], self.tq[ti]]), JOINT_LOWER, JOINT_UPPER)


_TABLES: dict[tuple[int, float], _TipTable] = {}


class ScriptedPickupExpert:
    """A phase machine: hover -> descend -> close -> squeeze -> lift -> hold. `reset(sim)`, then
    `act(sim)`."""

    PHASES = ("hover", "descend", "close", "squeeze", "lift", "hold")

    def __init__(self, params: ExpertParams | None = None, seed: int | None = None):
        self.p = params or ExpertParams()
        self.rng = np.random.default_rng(seed)
        self.phase = "hover"
        self._table: _TipTable | None = None

    def _tips_pose(self, sim: HandSimulator, gap: float, depth: float | None = None) -> np.ndarray:
        key = (id(sim.model), self.p.dip_ratio)
        if key not in _TABLES:
            _TABLES[key] = _TipTable(sim.model, sim.data.qpos.copy(), sim._hand_qpos, self.p.dip_ratio)
        p = self.p
        depth = p.depth if depth is None else depth
        finger = np.array([p.centre_x + gap / 2, 0.0, -depth])
        thumb = np.array([p.centre_x - gap / 2, p.centre_y, -depth])
        return _TABLES[key].pose(finger, thumb)

    def reset(self, sim: HandSimulator) -> None:
        self.phase, self._t = "hover", 0
        self._err = self.rng.normal(0.0, self.p.noise_xy, size=2) if self.p.noise_xy > 0 else np.zeros(2)
        self._xy = self._grasp_xy(sim)
        self.pre = self._tips_pose(sim, self.p.gap_open)
        self.post = self._tips_pose(sim, self.p.gap_closed)
        self.secure = self._tips_pose(sim, self.p.gap_closed, self.p.hold_depth)

    def _grasp_xy(self, sim: HandSimulator) -> np.ndarray:
        pos, quat = sim.object_pose()
        com = np.zeros(3)  # grasp around the centre of mass (the T-pipe's is off its origin)
        mujoco.mju_rotVecQuat(com, sim.model.body("object").ipos, quat)
        return (pos + com)[:2] - np.array([self.p.centre_x, self.p.centre_y]) + self._err

    def _wrist(self, z: float) -> np.ndarray:
        return np.clip(np.array([self._xy[0], self._xy[1], z]), WRIST_LOWER, WRIST_UPPER)

    def _arrived(self, sim: HandSimulator, target: np.ndarray) -> bool:
        return bool(np.max(np.abs(sim.wrist_position() - target)) < self.p.arrive_tol)

    def _next(self, phase: str) -> None:
        self.phase, self._t = phase, 0

    def act(self, sim: HandSimulator) -> np.ndarray:
        """The next 19-D action (16 joint targets then wrist xyz) for the simulator's current state."""
        p = self.p
        self._t += 1
        grip_z = p.depth + p.tip_clearance
        if self.phase == "hover":
            self._xy = self._grasp_xy(sim)  # follow the object until the descent starts
            q, w = self.pre, self._wrist(p.hover_z)
            if self._arrived(sim, w) or self._t > p.max_phase_steps:
                self._next("descend")
        elif self.phase == "descend":
            q, w = self.pre, self._wrist(grip_z)
            if self._arrived(sim, w) or self._t > p.max_phase_steps:
                self._next("close")
        elif self.phase == "close":
            a = min(1.0, self._t / p.close_steps)
            q = self._tips_pose(sim, (1 - a) * p.gap_open + a * p.gap_closed)
            w = self._wrist(grip_z)
            if a >= 1.0:
                self._next("squeeze")
        elif self.phase == "squeeze":
            q, w = self.post, self._wrist(grip_z)
            if self._t >= p.squeeze_steps:
                self._next("lift")
        elif self.phase == "lift":
            top = grip_z + p.lift_slow_z
            z = grip_z + p.lift_rate * self._t
            q = self.post if z < top else self.secure
            w = self._wrist(z if z < top else p.lift_z)
            if (z >= top and self._arrived(sim, w)) or self._t > p.max_phase_steps:
                self._next("hold")
        else:
            q, w = self.secure, self._wrist(p.lift_z)
        return np.concatenate([q, w])

    @property
    def done(self) -> bool:
        return self.phase == "hold"


class ScriptedPickupPolicy:
    """The expert as a reset policy on a `reboot_hand_sim` robot (the ResetRunner / training-loop
    interface)."""

    def __init__(self, robot, params: ExpertParams | None = None, seed: int | None = None):
        if getattr(robot, "simulator", None) is None:
            raise ValueError("ScriptedPickupPolicy needs a connected reboot_hand_sim robot (it reads the "
                             "simulator's object pose); on the real hand use a trained reset policy")
        self.robot = robot
        self.expert = ScriptedPickupExpert(params, seed=seed)

    def reset(self) -> None:
        self.expert.reset(self.robot.simulator)

    def act(self, observation: dict) -> dict[str, float]:
        from reboot_lerobot.hand.features import action_dict

        return action_dict(self.expert.act(self.robot.simulator))
