"""Gymnasium environments of the simulated REBOOT hand (registered on `import reboot_lerobot.sim`).

In-hand tasks (16-D absolute joint targets): the object starts resting in the palm at a random yaw (the
learned reset picks it up in many poses); a dropped object terminates the episode. Their ground-truth dense
reward, for state-based experiments (image-based runs replace it with VICE):

    r_t = -goal_angle_rad(o_{t+1}) + SUCCESS_BONUS * success - DROP_PENALTY * dropped   (reboot_lerobot.tasks)

Reset-v0 (19-D: 16 joint targets then wrist xyz): object anywhere on the table, success =
ready_to_manipulate(); reward 1 on success (sparse), the episode terminates there.
Reposition-v0 (19-D): the paper's simulated task, the 3-prong from anywhere on the table back to the centre;
see `RepositionEnv` for the reward scale.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from reboot_lerobot.hand.features import NUM_JOINTS, STATE_DIM
from reboot_lerobot.sim.simulator import (
    JOINT_LOWER,
    JOINT_UPPER,
    OBJECTS,
    WRIST_LOWER,
    WRIST_UPPER,
    HandSimulator,
)
from reboot_lerobot.tasks import (
    SUCCESS_TOL_DEG,
    TASK_OBJECT,
    TASKS,
    goal_angle_deg,
    ground_truth_reward,
)


class _HandEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, object_name: str, image_size: int, render_images: bool, include_object_state: bool,
                 max_episode_steps: int | None, action_low: np.ndarray, action_high: np.ndarray,
                 render_mode: str | None = None):
        if max_episode_steps is not None and max_episode_steps < 1:
            raise ValueError(
                f"max_episode_steps={max_episode_steps} must be >= 1 (or None: no own time limit)"
            )
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}; only 'rgb_array' or None are supported")
        self.render_mode = render_mode
        self.image_size = int(image_size)
        self.render_images = bool(render_images)
        self.include_object_state = bool(include_object_state)
        self.max_episode_steps = max_episode_steps
        self.sim = HandSimulator(object_name, image_size=image_size,
                                 render=render_images or render_mode is not None)
        self.action_space = spaces.Box(action_low.astype(np.float32), action_high.astype(np.float32),
                                       dtype=np.float32)
        obs: dict[str, spaces.Space] = {
            "agent_pos": spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32),
        }
        if self.render_images:
            img = spaces.Box(0, 255, (self.image_size, self.image_size, 3), np.uint8)
            obs["pixels"] = spaces.Dict({"overhead": img, "palm": img})
        if self.include_object_state:
            obs["object_state"] = spaces.Box(-np.inf, np.inf, self.sim.object_state().shape, np.float32)
        self.observation_space = spaces.Dict(obs)
        self._t = 0

    def _obs(self) -> dict[str, Any]:
        obs: dict[str, Any] = {"agent_pos": self.sim.agent_pos()}
        if self.render_images:
            obs["pixels"] = {"overhead": self.sim.render("overhead"), "palm": self.sim.render("palm")}
        if self.include_object_state:
            obs["object_state"] = self.sim.object_state()
        return obs

    def _check_action(self, action: np.ndarray) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action has shape {a.shape}; this env takes {self.action_space.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("action contains NaN or inf")
        return a

    def _step_arm(self, action) -> None:
        """One control step of the 19-D arm action (16 joint targets, then the wrist position)."""
        a = self._check_action(action)
        self.sim.set_joint_targets(a[:NUM_JOINTS])
        self.sim.set_wrist_target(a[NUM_JOINTS:])
        self.sim.step()
        self._t += 1

    def _time_up(self) -> bool:
        return self.max_episode_steps is not None and self._t >= self.max_episode_steps

    def render(self) -> np.ndarray | None:
        """Both cameras side by side (overhead | palm)."""
        if self.render_mode is None:
            return None
        return np.concatenate([self.sim.render("overhead"), self.sim.render("palm")], axis=1)

    def close(self) -> None:
        self.sim.close()


class InHandEnv(_HandEnv):
    """In-hand reorientation of one object toward a task's goal pose (see `reboot_lerobot.tasks`)."""

    def __init__(
        self,
        task: str = "three_prong_pose_a",
        image_size: int = 128,
        render_images: bool = True,
        include_object_state: bool = False,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
    ):
        if task not in TASKS:
            raise ValueError(f"task={task!r} is unknown; choose one of {TASKS}")
        self.task = task
        super().__init__(
            TASK_OBJECT[task],
            image_size,
            render_images,
            include_object_state,
            max_episode_steps,
            JOINT_LOWER,
            JOINT_UPPER,
            render_mode,
        )

    def _info(self) -> dict[str, Any]:
        angle = goal_angle_deg(self.task, self.sim.object_pose()[1])
        dropped = self.sim.object_dropped()
        return {
            "success": bool(angle <= SUCCESS_TOL_DEG and not dropped),
            "object_dropped": dropped,
            "goal_angle_deg": angle,
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.sim.reset_in_palm(self.np_random)
        self._t = 0
        return self._obs(), self._info()

    def step(self, action):
        a = self._check_action(action)
        self.sim.set_joint_targets(a)
        self.sim.step()
        self._t += 1
        info = self._info()
        reward = ground_truth_reward(math.radians(info["goal_angle_deg"]), info["object_dropped"])
        terminated = info["object_dropped"]
        truncated = self._time_up() and not terminated
        return self._obs(), float(reward), terminated, truncated, info


def _arm_bounds() -> tuple[np.ndarray, np.ndarray]:
    return np.concatenate([JOINT_LOWER, WRIST_LOWER]), np.concatenate([JOINT_UPPER, WRIST_UPPER])


class ResetEnv(_HandEnv):
    """Pick-up phase: reach, power-grasp and lift the object from anywhere on the table (palm down)."""

    def __init__(
        self,
        object: str = "three_prong",
        image_size: int = 128,
        render_images: bool = True,  # noqa: A002
        include_object_state: bool = False,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
    ):
        if object not in OBJECTS:
            raise ValueError(f"object={object!r} is unknown; choose one of {OBJECTS}")
        lo, hi = _arm_bounds()
        super().__init__(object, image_size, render_images, include_object_state, max_episode_steps, lo, hi,
                         render_mode)

    def _info(self) -> dict[str, Any]:
        return {"success": self.sim.ready_to_manipulate(), "object_dropped": self.sim.object_dropped()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.sim.reset_on_table(self.np_random)
        self._t = 0
        return self._obs(), self._info()

    def step(self, action):
        self._step_arm(action)
        info = self._info()
        terminated = info["success"]
        truncated = self._time_up() and not terminated
        return self._obs(), float(info["success"]), terminated, truncated, info


class RepositionEnv(_HandEnv):
    """The paper's simulated task: push the 3-prong from anywhere on the table back to the table centre.

    Ground-truth reward per step: r_t = -REWARD_SCALE * ||xy_object - xy_centre|| (metres), REWARD_SCALE = 5 /
    m, over a 100-step (10 s) episode; starts are 8-14 cm from the centre. Leaving the object where it starts
    returns about -55; the scripted pusher (`scripted.ScriptedPush`: reach behind it, sweep it back in ~3 s,
    hold clear) returns -15 to -30 (tests/test_sim_envs.py), i.e. about -20 when solved, the paper's scale.
    `info["success"]` = the object within SUCCESS_RADIUS of the centre.
    """

    REWARD_SCALE = 5.0
    SUCCESS_RADIUS = 0.02

    def __init__(self, image_size: int = 128, render_images: bool = True, include_object_state: bool = False,
                 max_episode_steps: int | None = None, render_mode: str | None = None):
        lo, hi = _arm_bounds()
        super().__init__(
            "three_prong",
            image_size,
            render_images,
            include_object_state,
            max_episode_steps,
            lo,
            hi,
            render_mode,
        )

    def _distance(self) -> float:
        return float(np.linalg.norm(self.sim.object_pose()[0][:2]))

    def _info(self) -> dict[str, Any]:
        d = self._distance()
        return {"success": d <= self.SUCCESS_RADIUS, "object_dropped": False, "distance_to_centre": d}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.sim.reset_on_table(self.np_random, min_radius=0.08, max_radius=0.14)
        self._t = 0
        return self._obs(), self._info()

    def step(self, action):
        self._step_arm(action)
        info = self._info()
        reward = -self.REWARD_SCALE * info["distance_to_centre"]
        truncated = self._time_up()
        return self._obs(), float(reward), False, truncated, info


def register_envs() -> None:
    """Register the ids once (safe to call again)."""
    ids = {
        "RebootHand/ThreeProngPoseA-v0": (
            "reboot_lerobot.sim.envs:InHandEnv",
            {"task": "three_prong_pose_a"},
            100,
        ),
        "RebootHand/ThreeProngPoseB-v0": (
            "reboot_lerobot.sim.envs:InHandEnv",
            {"task": "three_prong_pose_b"},
            100,
        ),
        "RebootHand/TPipe-v0": ("reboot_lerobot.sim.envs:InHandEnv", {"task": "t_pipe"}, 100),
        "RebootHand/Football-v0": ("reboot_lerobot.sim.envs:InHandEnv", {"task": "football"}, 100),
        "RebootHand/Reset-v0": ("reboot_lerobot.sim.envs:ResetEnv", {}, 80),
        "RebootHand/Reposition-v0": ("reboot_lerobot.sim.envs:RepositionEnv", {}, 100),
    }
    for env_id, (entry, kwargs, steps) in ids.items():
        if env_id not in gym.registry:
            # gym.make(id, max_episode_steps=N) overrides the default through gym's TimeLimit wrapper; the
            # classes also take max_episode_steps themselves when built directly.
            gym.register(env_id, entry_point=entry, kwargs=kwargs, max_episode_steps=steps)
