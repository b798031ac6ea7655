"""Recording reset demonstrations into the data layer's reset-demo dataset.

An episode is kept only when it ends in a success (the operator's success click, or in sim the expert's
pick-up reaching `ready_to_manipulate()`); a re-record, a failure, an exception or an unplugged device
discards the frames of the episode in progress, so no partial demo is ever saved as if complete.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from lerobot.teleoperators.utils import TeleopEvents

from reboot_lerobot.data import schemas as S
from reboot_lerobot.hand.features import ACTION_KEYS, WRIST_KEYS, action_vector, state_vector

logger = logging.getLogger(__name__)

# The paper: 160 demos for the first object, 30 for each new one (220 over the three objects).
FIRST_OBJECT_DEMOS = 160
NEW_OBJECT_DEMOS = 30


def default_num_demos(first_object: bool) -> int:
    return FIRST_OBJECT_DEMOS if first_object else NEW_OBJECT_DEMOS


class DemoSource(Protocol):
    """Who drives the robot during a demo: the SpaceMouse operator or the scripted sim expert."""

    def start_episode(self, robot: Any, observation: dict) -> None: ...

    def action(self, observation: dict) -> dict[str, float]: ...

    def outcome(self, robot: Any) -> str | None:
        """None = continue; "success" = save; "rerecord" / "failure" = discard and redo; "stop" = end."""


class SpaceMouseSource:
    """The operator: the cap moves the wrist from where it is, a button toggles the grasp, clicks end
    demos."""

    def __init__(self, teleop: Any, require_ready_in_sim: bool = True):
        self.teleop = teleop
        self.require_ready_in_sim = require_ready_in_sim

    def start_episode(self, robot: Any, observation: dict) -> None:
        self.teleop.reset_episode(np.array([observation[k] for k in WRIST_KEYS]))

    def action(self, observation: dict) -> dict[str, float]:
        self.teleop.send_feedback({k: observation[k] for k in WRIST_KEYS})
        return self.teleop.get_action()

    def outcome(self, robot: Any) -> str | None:
        from reboot_lerobot.teleop.spacemouse import STOP_RECORDING

        ev = self.teleop.get_teleop_events()
        if ev.get(STOP_RECORDING):
            return "stop"
        if ev.get(TeleopEvents.RERECORD_EPISODE):
            return "rerecord"
        if ev.get(TeleopEvents.SUCCESS):
            sim = getattr(robot, "simulator", None)
            if sim is not None and self.require_ready_in_sim and not sim.ready_to_manipulate():
                logger.warning("success clicked but the object is not ready to manipulate; re-recording")
                return "rerecord"
            return "success"
        return None


class ExpertSource:
    """The scripted pick-up expert (sim only); success = `ready_to_manipulate()` once it holds the object."""

    def __init__(self, expert: Any | None = None, hold_steps: int = 2):
        from reboot_lerobot.teleop.scripted_expert import ScriptedPickupExpert

        self.expert = expert or ScriptedPickupExpert()
        self.hold_steps = hold_steps
        self._ready_for = 0

    def start_episode(self, robot: Any, observation: dict) -> None:
        if getattr(robot, "simulator", None) is None:
            raise ValueError(
                "the scripted expert needs robot.type=reboot_hand_sim (it reads the object pose); "
                "on the real hand record with teleop=spacemouse"
            )
        self.robot = robot
        self.expert.reset(robot.simulator)
        self._ready_for = 0

    def action(self, observation: dict) -> dict[str, float]:
        from reboot_lerobot.hand.features import action_dict

        return action_dict(self.expert.act(self.robot.simulator))

    def outcome(self, robot: Any) -> str | None:
        if self.expert.done and robot.simulator.ready_to_manipulate():
            self._ready_for += 1  # a few frames of holding teach the policy to stay put once ready
            return "success" if self._ready_for > self.hold_steps else None
        return None


@dataclass
class RecordStats:
    saved: int = 0
    discarded: int = 0
    timeouts: int = 0
    steps_saved: list[int] = field(default_factory=list)
    seconds: float = 0.0


def demo_frame(observation: dict, action: dict, task: str, cameras: tuple[str, ...],
               env_state: np.ndarray | None = None) -> dict:
    frame = {S.STATE: state_vector(observation), S.ACTION: action_vector(action).astype(np.float32),
             "task": task}
    for cam in cameras:
        frame[S.image_key(cam)] = np.asarray(observation[cam], dtype=np.uint8)
    if env_state is not None:
        frame[S.ENV_STATE] = np.asarray(env_state, dtype=np.float32)
    return frame


def record_demos(robot: Any, source: DemoSource, writer: Any, task: str, num_episodes: int,
                 max_steps: int = 120, fps: float | None = None, max_attempts: int | None = None,
                 prepare_episode: Callable[[Any], None] | None = None, progress: bool = True) -> RecordStats:
    """Record `num_episodes` successful demos; returns counts. `fps` paces a real robot (None: as fast as it
    goes).

    `prepare_episode(robot)` puts the object back (sim: `robot.reset("table")`; real: the operator, during the
    pause it gives). `max_attempts` bounds the tries (default 3x the episodes) so a broken set-up cannot loop.
    """
    from reboot_lerobot.progress import progress_bar

    cameras = S.camera_names(writer.features)
    with_env = S.ENV_STATE in writer.features
    if with_env and getattr(robot, "simulator", None) is None:
        raise ValueError("the dataset has observation.environment_state, which only the simulator can fill; "
                         "record with include_env_state=false on the real hand")
    stats, t0 = RecordStats(), time.perf_counter()
    max_attempts = max_attempts or 3 * num_episodes
    bar = progress_bar(total=num_episodes, desc=f"reset demos ({task})", unit="demo", disable=not progress)
    attempts = 0
    try:
        while stats.saved < num_episodes and attempts < max_attempts:
            attempts += 1
            if prepare_episode is not None:
                prepare_episode(robot)
            outcome, steps = _one_episode(robot, source, writer, task, cameras, with_env, max_steps, fps)
            if outcome == "success":
                writer.save_episode()
                stats.saved += 1
                stats.steps_saved.append(steps)
                bar.update(1)
            else:
                writer.discard_episode()
                stats.discarded += 1
                stats.timeouts += outcome == "timeout"
                if outcome == "stop":
                    break
            bar.set_postfix(discarded=stats.discarded)
    except BaseException:
        writer.discard_episode()  # the partial episode never reaches the dataset
        raise
    finally:
        bar.close()
        stats.seconds = time.perf_counter() - t0
    if stats.saved < num_episodes:
        logger.warning("recorded %d of %d demos (%d attempts)", stats.saved, num_episodes, attempts)
    return stats


def _one_episode(robot, source, writer, task, cameras, with_env, max_steps, fps) -> tuple[str, int]:
    obs = robot.get_observation()
    source.start_episode(robot, obs)
    for t in range(1, max_steps + 1):
        tick = time.perf_counter()
        action = source.action(obs)
        missing = [k for k in ACTION_KEYS if k not in action]
        if missing:
            raise KeyError(f"the demo source gave an action without {missing}; reset demos need all 19 keys")
        env = robot.simulator.object_state() if with_env else None
        writer.add_frame(demo_frame(obs, action, task, cameras, env))
        robot.send_action(action)
        obs = robot.get_observation()
        result = source.outcome(robot)
        if result is not None:
            return result, t
        if fps:
            time.sleep(max(0.0, 1.0 / fps - (time.perf_counter() - tick)))
    return "timeout", max_steps
