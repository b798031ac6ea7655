"""The simulated hand: scene, joint order and limits, stability, determinism, cameras, phase set-ups."""

from __future__ import annotations

import hashlib

import mujoco
import numpy as np
import pytest

from reboot_lerobot.hand.features import FINGER_JOINTS
from reboot_lerobot.sim.model import scene_xml
from reboot_lerobot.sim.simulator import (
    CRADLE,
    JOINT_LOWER,
    JOINT_UPPER,
    OBJECTS,
    WRIST_LOWER,
    WRIST_READY,
    WRIST_UPPER,
    HandSimulator,
)
from reboot_lerobot.teleop.scripted_rates import gait_turns, reset_rates


@pytest.fixture(scope="module")
def sims():
    made = {o: HandSimulator(o, image_size=64, seed=0) for o in OBJECTS}
    yield made
    for s in made.values():
        s.close()


def test_scene_loads_with_the_contract_joint_order(sims):
    xml = scene_xml("three_prong")
    assert '<compiler angle="radian"' in xml and 'offsamples="0"' in xml
    for sim in sims.values():
        m = sim.model
        assert m.nu == 16
        assert [m.actuator(i).name for i in range(m.nu)] == list(FINGER_JOINTS)
        assert [m.joint(m.actuator_trnid[i, 0]).name for i in range(m.nu)] == list(FINGER_JOINTS)
        assert m.opt.timestep == pytest.approx(0.002)
        assert {m.camera(i).name for i in range(m.ncam)} == {"overhead", "palm"}
    assert np.all(JOINT_LOWER < 0) and np.all(JOINT_UPPER >= 0.44) and JOINT_UPPER.max() > 1.5  # radians
    assert np.all(WRIST_LOWER < WRIST_READY) and np.all(WRIST_READY < WRIST_UPPER)


def test_targets_are_clipped_and_nan_refused(sims):
    sim = sims["three_prong"]
    sim.reset_in_palm(np.random.default_rng(0))
    sent = sim.set_joint_targets(np.full(16, 10.0))
    assert np.allclose(sent, JOINT_UPPER)
    with pytest.raises(ValueError, match="NaN"):
        sim.set_joint_targets(np.full(16, np.nan))
    with pytest.raises(ValueError, match="16"):
        sim.set_joint_targets(np.zeros(15))
    assert np.allclose(
        sim.set_wrist_target([9.0, -9.0, 9.0]), [WRIST_UPPER[0], WRIST_LOWER[1], WRIST_UPPER[2]]
    )


def test_joint_targets_are_tracked(sims):
    sim = sims["three_prong"]
    sim.reset_in_palm(np.random.default_rng(1))
    target = CRADLE.copy()
    target[[1, 5, 9]] = 0.9  # raise the three long fingers
    sim.set_joint_targets(target)
    for _ in range(5):
        sim.step()
    assert np.max(np.abs(sim.joint_positions() - target)) < 0.12


@pytest.mark.parametrize("obj", OBJECTS)
def test_stable_in_palm_under_random_finger_motion(sims, obj):
    sim = sims[obj]
    rng = np.random.default_rng(7)
    drops = 0
    for _ in range(3):
        sim.reset_in_palm(rng)
        q = sim.joint_positions()
        for _ in range(30):
            q = np.clip(q + rng.normal(0.0, 0.2, 16), JOINT_LOWER, JOINT_UPPER)
            sim.set_joint_targets(q)
            sim.step()
            assert np.all(np.isfinite(sim.data.qpos)) and np.all(np.isfinite(sim.data.qvel))
            if sim.object_dropped():
                drops += 1
                break
    assert drops <= 1, f"{obj} fell out of the palm in {drops}/3 random-motion episodes"


def test_fingers_can_rotate_the_valve_about_z(sims):
    """A hand-written finger gait (curl, sweep ADB, lift, return) turns the 3-prong in the palm: more than 15
    degrees in 4 cycles from at least 3 of 12 in-palm starts (11/20 on 4.0.1-4.2.0), dropping none."""
    turns, drops = gait_turns(sims["three_prong"], range(12))
    assert sum(abs(t) > 15.0 for t in turns) >= 3 and drops == 0, turns


def test_random_finger_targets_knock_the_valve_about_but_the_cradle_holds_it(sims):
    """What an RL learner explores with: uniform random joint targets turn the valve by degrees, not fractions
    of one (at the palm centre no finger reached it: 0.6 degrees median), and the cradle pose keeps it
    still."""
    sim = sims["three_prong"]
    rng = np.random.default_rng(0)

    def yaw() -> float:
        w, _, _, z = sim.object_pose()[1]
        return float(np.degrees(2 * np.arctan2(z, w)))

    turned = []
    for ep in range(3):
        sim.reset_in_palm(np.random.default_rng(ep))
        y0, most = yaw(), 0.0
        for _ in range(40):
            sim.set_joint_targets(rng.uniform(JOINT_LOWER, JOINT_UPPER))
            sim.step()
            most = max(most, abs((yaw() - y0 + 180) % 360 - 180))
        turned.append(most)
    assert np.median(turned) > 5.0, f"random finger targets turned the valve only {turned} degrees"
    for ep in (4, 5, 6):  # 5 and 6 are the worst of 12 starts measured: it settles 2-3.6 degrees, then stays
        sim.reset_in_palm(np.random.default_rng(ep))
        y0 = yaw()
        sim.set_joint_targets(CRADLE)
        for _ in range(20):
            sim.step()
        assert abs((yaw() - y0 + 180) % 360 - 180) < 5.0 and sim.object_in_palm()  # inside the success angle


def _rollout_hash(seed: int) -> str:
    sim = HandSimulator("t_pipe", image_size=32, seed=seed)
    rng = np.random.default_rng(123)
    h = hashlib.sha256()
    for _ in range(8):
        sim.set_joint_targets(rng.uniform(JOINT_LOWER, JOINT_UPPER))
        sim.step()
        h.update(sim.data.qpos.tobytes())
    h.update(sim.render("overhead").tobytes())
    sim.close()
    return h.hexdigest()


def test_same_seed_same_actions_identical():
    assert _rollout_hash(3) == _rollout_hash(3)
    assert _rollout_hash(3) != _rollout_hash(4)


@pytest.mark.parametrize("size", [64, 128])
def test_both_cameras_render_nontrivial_images(size):
    sim = HandSimulator("three_prong", image_size=size, seed=0)
    try:
        for cam in ("overhead", "palm"):
            img = sim.render(cam)
            assert img.shape == (size, size, 3) and img.dtype == np.uint8
            assert img.std() > 10.0, f"{cam} looks blank"
            purple = (img[..., 2] > 100) & (img[..., 0] > 60) & (img[..., 1] < 90)
            assert purple.mean() > 0.005, f"the purple valve is not visible in {cam}"
        a = sim.render("overhead")
        a[:] = 0
        assert sim.render("overhead").std() > 10.0  # returned arrays are copies
    finally:
        sim.close()


def test_render_false_never_renders():
    sim = HandSimulator("football", render=False, seed=0)
    with pytest.raises(RuntimeError, match="render=False"):
        sim.render("overhead")
    assert not sim._renderers
    sim.close()


def test_object_state_layout(sims):
    sim = sims["football"]
    sim.reset_in_palm(np.random.default_rng(2))
    s = sim.object_state()
    pos, quat = sim.object_pose()
    assert s.shape == (13,) and s.dtype == np.float32
    assert np.allclose(s[:3], pos, atol=1e-6) and np.allclose(s[3:7], quat, atol=1e-6)
    assert np.isclose(np.linalg.norm(quat), 1.0)
    assert sim.agent_pos().shape == (19,)


def test_reset_in_palm_and_drop_detection(sims):
    sim = sims["three_prong"]
    sim.reset_in_palm(np.random.default_rng(5))
    assert sim.object_in_palm() and not sim.object_dropped()
    assert np.allclose(sim.wrist_position(), WRIST_READY, atol=0.01)
    sim.place_object(np.array([0.0, 0.0, 0.05]), np.array([1.0, 0, 0, 0]))
    assert sim.object_dropped()


@pytest.mark.parametrize("obj", OBJECTS)
def test_pick_up_then_hand_over_rates(obj):
    """The scripted pick-up lifts the object (reset success) and the hand-over puts it in the palm, as rates
    over 20 table starts: one trajectory flips with a MuJoCo release or a CPU, a rate does not. Measured on
    4.0.1, 4.1.0 and 4.2.0 over 100 starts (docs/results/sim_engine): pick-up 0.43 / 0.52 / 0.73, hand-over
    given a pick-up 0.51-0.53 / 0.63 / 0.53 (3-prong / T-pipe / football). The floors sit near the 95 % Wilson
    lower bound of those rates at n = 20 (a hand-over over ~9 pick-ups: 0.12), so an unchanged engine fails
    them about 1 % of the time and a broken hand-over (say half the rate) about half of the time."""
    sim = HandSimulator(obj, render=False, seed=0)
    try:
        rates = reset_rates(sim, range(20))
    finally:
        sim.close()
    floor = {"three_prong": 0.15, "t_pipe": 0.25, "football": 0.45}[obj]
    assert rates.pickup_rate >= floor, rates
    assert rates.handover_rate >= 0.12, rates


def test_bad_arguments_name_the_field():
    with pytest.raises(ValueError, match="object_name"):
        HandSimulator("teapot")
    with pytest.raises(ValueError, match="camera"):
        HandSimulator(cameras=("side",))
    with pytest.raises(ValueError, match="image_size"):
        HandSimulator(image_size=2)


def test_mj_model_is_valid_for_each_object():
    for obj in OBJECTS:
        m = mujoco.MjModel.from_xml_string(scene_xml(obj))
        assert m.nbody >= 17
