"""Success functions at the paper's 5 degree boundary and across the objects' symmetries."""

from __future__ import annotations

import math

import numpy as np
import pytest

from reboot_lerobot.tasks import TASKS, goal_angle_deg, is_success


def yaw(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)])


def about(axis: tuple[float, float, float], deg: float) -> np.ndarray:
    a = math.radians(deg)
    v = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.array([math.cos(a / 2), *(math.sin(a / 2) * v)])


def mul(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = q1
    w2, x2, y2, z2 = q2
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


# task -> yaw (deg) at which the goal is met exactly
GOAL_YAW = {"three_prong_pose_a": 0.0, "three_prong_pose_b": 180.0, "t_pipe": 180.0, "football": 0.0}


@pytest.mark.parametrize("task", TASKS)
def test_five_degree_boundary(task):
    g = GOAL_YAW[task]
    assert goal_angle_deg(task, yaw(g)) == pytest.approx(0.0, abs=1e-6)
    for off in (4.9, -4.9):
        assert is_success(task, yaw(g + off)), (task, off)
        assert goal_angle_deg(task, yaw(g + off)) == pytest.approx(4.9, abs=1e-6)
    for off in (5.1, -5.1):
        assert not is_success(task, yaw(g + off)), (task, off)
    assert is_success(task, yaw(g + 5.1), tol_deg=6.0)


@pytest.mark.parametrize("task", ["three_prong_pose_a", "three_prong_pose_b"])
def test_three_prong_three_fold_symmetry(task):
    g = GOAL_YAW[task]
    for k in range(3):
        assert is_success(task, yaw(g + 120.0 * k + 4.9))
        assert not is_success(task, yaw(g + 120.0 * k + 5.1))
    # the worst yaw is 60 degrees from every leg's goal
    assert goal_angle_deg(task, yaw(g + 60.0)) == pytest.approx(60.0, abs=1e-6)


def test_pose_a_and_b_are_sixty_degrees_apart():
    for y in np.linspace(-180, 180, 37):
        a = goal_angle_deg("three_prong_pose_a", yaw(y))
        b = goal_angle_deg("three_prong_pose_b", yaw(y))
        # a leg at the wall is 60 deg from the nearest "robot" leg
        assert a + b == pytest.approx(60.0, abs=1e-6)
    assert not is_success("three_prong_pose_b", yaw(0.0))
    assert is_success("three_prong_pose_b", yaw(60.0))


def test_football_either_end_t_pipe_one_end():
    assert is_success("football", yaw(180.0 + 4.9))
    assert goal_angle_deg("football", yaw(90.0)) == pytest.approx(90.0, abs=1e-6)
    assert not is_success("t_pipe", yaw(0.0))  # stem at the wall, not the robot
    assert goal_angle_deg("t_pipe", yaw(0.0)) == pytest.approx(180.0, abs=1e-6)


@pytest.mark.parametrize("task", TASKS)
def test_heading_not_tilt_decides(task):
    g = yaw(GOAL_YAW[task])
    # tilting the goal axis out of the table plane (about world y) keeps its heading: still a success ...
    for tilt in (5.1, 30.0, 59.0):
        assert goal_angle_deg(task, mul(about((0, 1, 0), tilt), g)) == pytest.approx(0.0, abs=1e-6)
    # ... until it stands up (more than 60 degrees): then no axis points anywhere
    if task != "three_prong_pose_a" and task != "three_prong_pose_b":
        assert not is_success(task, mul(about((0, 1, 0), 61.0), g))
    # a heading error survives a tilt: the axis pitched 20 deg up, then headed 4.9 / 5.1 deg off the goal
    assert is_success(task, mul(yaw(GOAL_YAW[task] + 4.9), about((0, 1, 0), 20.0)))
    assert not is_success(task, mul(yaw(GOAL_YAW[task] + 5.1), about((0, 1, 0), 20.0)))
    # rolling about the goal axis itself changes nothing
    assert goal_angle_deg(task, mul(about((1, 0, 0), 40.0), g)) == pytest.approx(0.0, abs=1e-6)


def test_batched_angles_match_single():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(64, 4))
    from reboot_lerobot.tasks import goal_angles_deg

    for task in TASKS:
        np.testing.assert_allclose(goal_angles_deg(task, q), [goal_angle_deg(task, x) for x in q], atol=1e-9)


def test_quaternion_sign_and_scale_do_not_matter():
    q = yaw(123.0)
    for task in TASKS:
        assert goal_angle_deg(task, -q) == pytest.approx(goal_angle_deg(task, q))
        assert goal_angle_deg(task, 3.0 * q) == pytest.approx(goal_angle_deg(task, q))


def test_bad_input_names_the_problem():
    with pytest.raises(ValueError, match="unknown task"):
        goal_angle_deg("pose_c", yaw(0))
    with pytest.raises(ValueError, match="object_quat"):
        goal_angle_deg("football", np.array([1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="zero norm"):
        goal_angle_deg("football", np.zeros(4))
