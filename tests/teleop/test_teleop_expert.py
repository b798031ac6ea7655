"""The scripted pick-up expert succeeds on most simulated resets (state only, no rendering)."""

from __future__ import annotations

import numpy as np

from reboot_lerobot.sim.simulator import HandSimulator
from reboot_lerobot.teleop.scripted_expert import ScriptedPickupExpert


def _pickups(obj: str, n: int, max_steps: int = 60) -> int:
    sim = HandSimulator(obj, render=False, seed=0)
    expert = ScriptedPickupExpert(seed=0)
    ok = 0
    for ep in range(n):
        sim.reset_on_table(np.random.default_rng(1000 + ep))
        expert.reset(sim)
        for _ in range(max_steps):
            a = expert.act(sim)
            assert a.shape == (19,) and np.all(np.isfinite(a))
            sim.set_joint_targets(a[:16])
            sim.set_wrist_target(a[16:])
            sim.step()
            if expert.done and sim.ready_to_manipulate():
                ok += 1
                break
    sim.close()
    return ok


def test_expert_picks_up_the_valve():
    assert _pickups("three_prong", 10) >= 7


def test_expert_picks_up_the_football():
    assert _pickups("football", 5) >= 3
