"""The simulated tasks as a LeRobot env, `--env.type=reboot_hand`, so stock `lerobot-eval` evaluates a trained
policy on them (registered when LeRobot imports the `lerobot_env_reboot_hand` plugin):

    lerobot-eval --policy.path=outputs/rl_gym/policy --env.type=reboot_hand --env.task=three_prong_pose_a \
        --env.image_size=64 --eval.n_episodes=10 --eval.batch_size=1 --output_dir=outputs/eval/pose_a

`--env.task` is an in-hand task (`reboot_lerobot.tasks.TASKS`), `reset` or `reposition`; the envs are the
`RebootHand/*` Gymnasium ids, whose `agent_pos` / `pixels.<camera>` observations LeRobot maps onto
`observation.state` / `observation.images.<camera>` as the policies were trained on. LeRobot counts a success
from `info["is_success"]`; these envs say `success`, so each is wrapped to say both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from reboot_lerobot.hand.features import CAMERAS, NUM_JOINTS, STATE_DIM
from reboot_lerobot.tasks import TASKS

# --env.task -> the Gymnasium id (registered by reboot_lerobot.sim.envs.register_envs)
GYM_IDS: dict[str, str] = {
    "three_prong_pose_a": "RebootHand/ThreeProngPoseA-v0",
    "three_prong_pose_b": "RebootHand/ThreeProngPoseB-v0",
    "t_pipe": "RebootHand/TPipe-v0",
    "football": "RebootHand/Football-v0",
    "reset": "RebootHand/Reset-v0",
    "reposition": "RebootHand/Reposition-v0",
}
ARM_ACTION_DIM = NUM_JOINTS + 3  # reset / reposition: joint targets, then the wrist position


class _IsSuccess(gym.Wrapper):
    """Adds LeRobot's `is_success` to the env's `success`."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "is_success": bool(info.get("success", False))}


@EnvConfig.register_subclass("reboot_hand")
@dataclass
class RebootHandEnv(EnvConfig):
    """One simulated REBOOT task at the control rate of the hand (10 Hz)."""

    task: str | None = "three_prong_pose_a"
    fps: int = 10
    episode_length: int = 100
    image_size: int = 64  # the policy's camera size (reboot-train / reboot-rl-gym default to 64)
    render_images: bool = True  # False for a state-only policy
    render_mode: str = "rgb_array"  # the videos lerobot-eval writes (both cameras side by side)
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.task not in GYM_IDS:
            raise ValueError(f"env.task={self.task!r} is unknown; choose one of {sorted(GYM_IDS)}, "
                             "e.g. --env.task=three_prong_pose_a")
        if self.episode_length < 1 or self.image_size < 8:
            raise ValueError(f"env.episode_length={self.episode_length} must be >= 1 and env.image_size="
                             f"{self.image_size} >= 8")
        action_dim = NUM_JOINTS if self.task in TASKS else ARM_ACTION_DIM
        self.features = {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,)),
                         "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,))}
        self.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
        if self.render_images:
            for cam in CAMERAS:
                self.features[cam] = PolicyFeature(type=FeatureType.VISUAL,
                                                   shape=(self.image_size, self.image_size, 3))
                self.features_map[cam] = f"{OBS_IMAGES}.{cam}"

    @property
    def package_name(self) -> str:
        return "reboot_lerobot.sim"  # importing it registers the ids

    @property
    def gym_id(self) -> str:
        return GYM_IDS[self.task]

    @property
    def gym_kwargs(self) -> dict:
        return {"image_size": self.image_size, "render_images": self.render_images,
                "render_mode": self.render_mode, "max_episode_steps": self.episode_length}

    def create_envs(
        self, n_envs: int, use_async_envs: bool = False
    ) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        """LeRobot's single-task layout, {type: {0: VectorEnv}}, of `_IsSuccess`-wrapped envs."""
        import reboot_lerobot.sim  # noqa: F401  (registers the RebootHand ids)

        def make_one() -> gym.Env:
            return _IsSuccess(
                gym.make(self.gym_id, disable_env_checker=self.disable_env_checker, **self.gym_kwargs)
            )

        async_ = use_async_envs and n_envs > 1
        vec_cls = gym.vector.AsyncVectorEnv if async_ else gym.vector.SyncVectorEnv
        extra = {"context": "forkserver"} if async_ else {}
        vec = vec_cls([make_one] * n_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP, **extra)
        return {self.type: {0: vec}}


__all__ = ["GYM_IDS", "RebootHandEnv"]
