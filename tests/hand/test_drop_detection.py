"""The real hand's drop detection from its own palm camera, checked on the sim twin's rendered palm camera
(the closest real sensor here): calibration separates an empty palm from a held object, an episode on a robot
without a simulator (as the real hand) ends when the object falls and not before, and the reference file holds
only arrays. A real-hand training config without a reference is refused before any port opens."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from lerobot.robots.utils import make_robot_from_config

from reboot_lerobot.hand.config_reboot_hand import RebootHandConfig
from reboot_lerobot.hand.drop_detection import PalmDropDetector, palm_signature, record_drop_reference
from reboot_lerobot.loop.episode import run_in_hand_episode
from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig
from reboot_lerobot.sim.simulator import WRIST_READY


class RealLike:
    """The sim twin seen as the real hand sees itself: observations and actions, no simulator to ask."""

    def __init__(self, robot):
        self._robot = robot

    def get_observation(self) -> dict:
        return self._robot.get_observation()

    def send_action(self, action: dict) -> dict:
        return self._robot.send_action(action)


@pytest.fixture(scope="module")
def sim_robot():
    robot = make_robot_from_config(RebootHandSimConfig(object="three_prong", image_size=64, start="palm"))
    robot.connect()
    yield robot
    robot.disconnect()


def _remove(robot, where: tuple[float, float] = (0.3, 0.3)) -> None:
    """The object off the hand, onto the table at an offset from the palm (calibration uses the default)."""
    sim = robot.simulator
    far = sim.palm_centre() + np.array([*where, 0.0])
    far[2] = 0.05
    sim.place_object(far, np.array([1.0, 0, 0, 0]))


@pytest.fixture(scope="module")
def detector(sim_robot) -> PalmDropDetector:
    return record_drop_reference(
        sim_robot,
        frames=12,
        rng=np.random.default_rng(0),
        on_remove=lambda: _remove(sim_robot),
        on_place=lambda: sim_robot.reset("palm"),
    )


def test_calibration_separates_empty_and_holding(detector, sim_robot):
    sim_robot.reset("palm")
    held = sim_robot.get_observation()["palm"]
    assert detector.distance(held) > detector.threshold
    _remove(sim_robot, (0.25, -0.3))
    sim_robot.send_action({})  # one control step
    assert detector.distance(sim_robot.get_observation()["palm"]) < detector.threshold


def test_episode_on_the_real_hand_path_ends_when_the_object_falls(detector, sim_robot):
    sim_robot.reset("palm")
    rng = np.random.default_rng(1)
    steps = {"n": 0}
    home = np.array(sim_robot.simulator.data.ctrl[:16])

    def act(frame):
        steps["n"] += 1
        if steps["n"] == 12:
            _remove(sim_robot, (-0.2, 0.35))  # the object falls during step 12, elsewhere than in calibration
        return home + rng.uniform(-0.1, 0.1, 16)

    episode = run_in_hand_episode(RealLike(sim_robot), act, "three_prong_pose_a", 40,
                                  np.array(WRIST_READY), drop_detector=detector)
    assert episode.dropped and episode.terminated[-1] and not any(episode.terminated[:-1])
    # seen within `consecutive` frames, not before
    assert 12 <= episode.num_steps <= 11 + detector.consecutive


def test_real_hand_path_needs_a_detector(sim_robot):
    with pytest.raises(ValueError, match="drop_detector"):
        run_in_hand_episode(RealLike(sim_robot), lambda f: np.zeros(16), "three_prong_pose_a", 2,
                            np.array(WRIST_READY))


def test_reference_round_trip_without_pickle(detector, tmp_path: Path):
    path = detector.save(tmp_path / "palm.npz")
    back = PalmDropDetector.load(path)
    assert back.threshold == pytest.approx(detector.threshold) and np.array_equal(back.empty, detector.empty)
    np.save(tmp_path / "evil.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    (tmp_path / "evil.npz").write_bytes((tmp_path / "evil.npy").read_bytes())
    with pytest.raises(Exception):  # noqa: B017  (not an npz of plain arrays: refused, never unpickled)
        PalmDropDetector.load(tmp_path / "evil.npz")
    with pytest.raises(FileNotFoundError, match="reboot-calibrate-drop"):
        PalmDropDetector.load(tmp_path / "missing.npz")


def test_calibration_refuses_a_camera_that_cannot_tell():
    rng = np.random.default_rng(0)
    same = [rng.integers(0, 255, (32, 32, 3), dtype=np.uint8) for _ in range(4)]
    with pytest.raises(ValueError, match="cannot tell an empty palm"):
        PalmDropDetector.calibrate(same, same[:2])
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        palm_signature(np.zeros((32, 32)))


def test_real_hand_training_config_needs_the_reference(tmp_path: Path):
    from reboot_lerobot.loop.config import RebootTrainConfig, RewardConfig

    robot = RebootHandConfig(calibration_dir=tmp_path)
    with pytest.raises(ValueError, match="--drop_reference"):
        RebootTrainConfig(robot=robot, reward=RewardConfig(goal_root=str(tmp_path)))
    RebootTrainConfig(robot=robot, reward=RewardConfig(goal_root=str(tmp_path)), drop_reference="palm.npz")


def test_calibrate_cli_on_the_sim_twin(tmp_path: Path):
    from reboot_lerobot.cli.calibrate_drop import CalibrateDropConfig, calibrate

    out = calibrate(CalibrateDropConfig(output=str(tmp_path / "palm.npz"), frames=5))
    assert Path(out["output"]).exists() and out["threshold"] > 0
    with pytest.raises(FileExistsError, match="never overwritten"):
        CalibrateDropConfig(output=str(tmp_path / "palm.npz"))
