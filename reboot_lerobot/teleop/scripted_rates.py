"""Success rates of the simulator's scripted behaviours over many seeds: the pick-up expert, the hand-over
(`go_to_ready`), a hand-written rotation gait, and holding still under random finger motion.

One trajectory of a contact-rich scripted motion flips between success and failure with a MuJoCo release or a
CPU's floating-point path (the hand-over passed on 4.0.1 and failed on 4.2.0 for one seed on one machine);
rates over many seeds do not. (It lives beside the pick-up expert, above the simulator.)
`scripts/measure_sim_engine.py` reports these per MuJoCo release and the tests assert them with margins.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from reboot_lerobot.hand.constants import JOINT_LOWER, JOINT_UPPER
from reboot_lerobot.rates import wilson_interval
from reboot_lerobot.sim.simulator import CRADLE, HandSimulator
from reboot_lerobot.teleop.scripted_expert import ScriptedPickupExpert

PICKUP_STEPS = 60  # the reset episode length the demos and `test_sim` use


@dataclass
class ResetRates:
    episodes: int
    picked_up: int  # ready_to_manipulate after the pick-up expert
    in_palm: int  # of those, resting in the palm after the hand-over

    @property
    def pickup_rate(self) -> float:
        return self.picked_up / self.episodes

    @property
    def handover_rate(self) -> float:
        """Hand-over success given a pick-up (nan when nothing was picked up)."""
        return self.in_palm / self.picked_up if self.picked_up else float("nan")


def reset_rates(sim: HandSimulator, seeds: range) -> ResetRates:
    """The scripted pick-up from a random table start, then the hand-over, once per seed."""
    picked, in_palm = 0, 0
    for seed in seeds:
        sim.reset_on_table(np.random.default_rng(100 + seed))
        expert = ScriptedPickupExpert(seed=seed)
        expert.reset(sim)
        for _ in range(PICKUP_STEPS):
            a = expert.act(sim)
            sim.set_joint_targets(a[:16])
            sim.set_wrist_target(a[16:])
            sim.step()
        if sim.ready_to_manipulate():
            picked += 1
            in_palm += int(sim.go_to_ready())
    return ResetRates(len(seeds), picked, in_palm)


def _yaw_deg(sim: HandSimulator) -> float:
    w, _, _, z = sim.object_pose()[1]
    return float(np.degrees(2 * np.arctan2(z, w)))


def _gait_pose(adb: float, curl: tuple[float, float, float]) -> np.ndarray:
    q = CRADLE.copy()
    for f in range(3):
        q[4 * f : 4 * f + 4] = [adb, *curl]
    return q


_DOWN, _UP = (1.2, 1.75, 0.9), (0.3, 0.3, 0.2)
SWEEP = tuple(_gait_pose(a, c) for a, c in ((-0.44, _UP), (-0.44, _DOWN), (-0.44, _DOWN), (0.0, _DOWN),
                                             (0.44, _DOWN), (0.44, _UP)))


def gait_turns(sim: HandSimulator, seeds: range, cycles: int = 4) -> tuple[list[float], int]:
    """Net yaw (degrees) a hand-written curl-sweep-lift gait turns the object in `cycles` cycles, per seed,
    and how many starts ended with the object dropped."""
    turns, drops = [], 0
    for seed in seeds:
        sim.reset_in_palm(np.random.default_rng(seed))
        total, prev = 0.0, _yaw_deg(sim)
        for _ in range(cycles):
            for q in SWEEP:
                sim.set_joint_targets(q)
                sim.step()
                sim.step()
            y = _yaw_deg(sim)
            total += (y - prev + 180) % 360 - 180
            prev = y
        turns.append(total)
        drops += int(sim.object_dropped())
    return turns, drops


def random_motion_drops(sim: HandSimulator, seeds: range, steps: int = 30, sigma: float = 0.2) -> int:
    """Starts, out of len(seeds), in which random-walk finger targets knocked the object out of the palm."""
    drops = 0
    for seed in seeds:
        rng = np.random.default_rng(seed)
        sim.reset_in_palm(rng)
        q = sim.joint_positions()
        for _ in range(steps):
            q = np.clip(q + rng.normal(0.0, sigma, 16), JOINT_LOWER, JOINT_UPPER)
            sim.set_joint_targets(q)
            sim.step()
            if sim.object_dropped():
                drops += 1
                break
    return drops


def measure(object_name: str, reset_seeds: int = 50, gait_seeds: int = 20, motion_seeds: int = 20,
            native_ccd: bool = False) -> dict:
    """`native_ccd` switches the engine's own convex collider back on, to measure what the model's libccd
    setting (sim/model.py) buys across releases."""
    sim = HandSimulator(object_name, render=False, seed=0)
    if native_ccd:
        sim.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_NATIVECCD)
    try:
        resets = reset_rates(sim, range(reset_seeds))
        turns, gait_drops = gait_turns(sim, range(gait_seeds)) if object_name == "three_prong" else ([], 0)
        motion = random_motion_drops(sim, range(motion_seeds))
    finally:
        sim.close()
    out: dict = {
        "object": object_name,
        "native_ccd": native_ccd,
        "reset": {**asdict(resets), "pickup_rate": resets.pickup_rate, "handover_rate": resets.handover_rate,
                  "pickup_rate_95ci": wilson_interval(resets.picked_up, resets.episodes),
                  "handover_rate_95ci": wilson_interval(resets.in_palm, resets.picked_up)},
        "random_motion": {"starts": motion_seeds, "drops": motion},
    }
    if turns:
        out["gait"] = {
            "starts": gait_seeds,
            "drops": gait_drops,
            "mean_abs_turn_deg": float(np.mean(np.abs(turns))),
            "turned_over_15deg": int(sum(abs(t) > 15.0 for t in turns)),
        }
    return out
