"""A scripted pusher for Reposition-v0 (it reads the object's true position, so sim only).

The pick-up expert for reset demonstrations lives in `reboot_lerobot.teleop.scripted_expert` (it stands in for
the person with the SpaceMouse). Actions are the robot's 19-D order: 16 joint targets then the wrist position.
"""

from __future__ import annotations

import numpy as np

from reboot_lerobot.sim.simulator import HandSimulator

# Fingers straight down from the palm (MCP at 90 degrees), a rigid row that sweeps the object (FINGER_JOINTS order).
CLAW_DOWN = np.array([0.0, 1.57, 0.0, 0.0] * 3 + [1.57, 0.0, 0.0, 0.0])


class ScriptedPush:
    """Pushes the object back to the table centre with the row of straight fingers (the Reposition-v0 expert).

    Raise, place the finger row behind the object (on the side away from the centre), lower it to just above the
    table, sweep it toward the centre, then lift clear. Closed loop on the object's position while sweeping.
    """

    FINGER_ROW = np.array([0.069, 0.0])  # the finger row's position relative to the wrist (world xy, palm down)
    STAND_OFF = 0.13  # finger row this far behind the object centre when lowered (clear of it in any direction)
    CONTACT = 0.06  # finger row this far behind the object centre at the end of the sweep (object radius + finger)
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
