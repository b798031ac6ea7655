"""Feature sets of the three dataset kinds every REBOOT stage exchanges (DESIGN §4, docs/interfaces.md).

One function per kind returns a LeRobot v3.0 ``features`` dict. Every vector carries ``names`` so a dataset
read years later still says which column is which joint; images carry ``["height", "width", "channels"]``
because LeRobot's ``dataset_to_policy_features`` reads the channel position from them.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Literal

from reboot_lerobot.hand.features import ACTION_KEYS, CAMERAS, JOINT_KEYS, STATE_KEYS

Storage = Literal["image", "video"]
DatasetKind = Literal["reset_demos", "goal_images", "replay"]
KINDS: tuple[str, ...] = ("reset_demos", "goal_images", "replay")

STATE = "observation.state"
ENV_STATE = "observation.environment_state"
IMAGE_PREFIX = "observation.images."
ACTION = "action"
REWARD = "next.reward"
DONE = "next.done"
TRUNCATED = "next.truncated"
SUCCESS = "next.success"
REWARD_SOURCE = "complementary_info.reward_source"
IS_FINAL_OBS = "complementary_info.is_final_obs"
GOAL_ROUND = "complementary_info.goal_round"
GOAL_ANGLE = "complementary_info.goal_angle_deg"
# Action names of relative in-hand control (`--learner.joint_step_rad`): offsets from the present positions.
RELATIVE_JOINT_KEYS: tuple[str, ...] = tuple(f"{k}.delta" for k in JOINT_KEYS)

ENV_STATE_NAMES: tuple[str, ...] = (
    "obj.x", "obj.y", "obj.z", "obj.qw", "obj.qx", "obj.qy", "obj.qz",
    "obj.vx", "obj.vy", "obj.vz", "obj.wx", "obj.wy", "obj.wz",
)


class RewardSource(IntEnum):
    """Who produced a replay row's ``next.reward``; stored per row so mixed datasets stay auditable."""

    NONE = 0  # not labelled yet (e.g. the final-observation row, or recorded without any reward)
    ENV = 1  # simulator ground truth
    VICE_LIVE = 2  # the task's live VICE classifier at collection time
    VICE_FROZEN = 3  # written by reboot-freeze-rewards from a fixed classifier checkpoint


def image_key(camera: str) -> str:
    return f"{IMAGE_PREFIX}{camera}"


def _check_storage(storage: str) -> None:
    if storage not in ("image", "video"):
        raise ValueError(f"storage={storage!r} is not supported; use storage='image' (PNG in parquet, the "
                         "default, fast to read on CPU) or storage='video' (AV1 mp4, ~10x smaller)")


def _check_image_size(image_size: int) -> None:
    if not isinstance(image_size, int) or image_size <= 0:
        raise ValueError(f"image_size={image_size!r} must be a positive int (pixels per side, e.g. 128)")


def _vector(names: tuple[str, ...] | list[str], dtype: str = "float32") -> dict:
    return {"dtype": dtype, "shape": (len(names),), "names": list(names)}


def _scalar(dtype: str) -> dict:
    return {"dtype": dtype, "shape": (1,), "names": None}


def observation_features(image_size: int = 128, storage: Storage = "image",
                         cameras: tuple[str, ...] = CAMERAS, include_env_state: bool = False) -> dict:
    """State (16 joints then wrist xyz), one image per camera, and optionally the privileged object state."""
    _check_storage(storage)
    _check_image_size(image_size)
    feats: dict[str, dict] = {STATE: _vector(STATE_KEYS)}
    for cam in cameras:
        feats[image_key(cam)] = {"dtype": storage, "shape": (image_size, image_size, 3),
                                 "names": ["height", "width", "channels"]}
    if include_env_state:
        feats[ENV_STATE] = _vector(ENV_STATE_NAMES)
    return feats


def reset_demo_features(image_size: int = 128, storage: Storage = "image", cameras: tuple[str, ...] = CAMERAS,
                        include_env_state: bool = False) -> dict:
    """Reset demonstrations: the robot's 19-D action (16 joint targets then wrist xyz); task string =
    object."""
    feats = observation_features(image_size, storage, cameras, include_env_state)
    feats[ACTION] = _vector(ACTION_KEYS)
    return feats


def goal_features(image_size: int = 128, storage: Storage = "image", cameras: tuple[str, ...] = CAMERAS,
                  include_env_state: bool = False) -> dict:
    """Goal images: the observation, the random action executed and the collection round.

    With ``include_env_state`` (sim) the ground-truth angle to the goal is kept too, to audit the goal set.
    """
    feats = observation_features(image_size, storage, cameras, include_env_state)
    feats[ACTION] = _vector(ACTION_KEYS)
    feats[GOAL_ROUND] = _scalar("int64")
    if include_env_state:
        feats[GOAL_ANGLE] = _scalar("float32")
    return feats


def replay_features(image_size: int = 128, storage: Storage = "image", cameras: tuple[str, ...] = CAMERAS,
                    include_env_state: bool = False, action_dim: int = len(JOINT_KEYS),
                    relative_actions: bool = False) -> dict:
    """In-hand replay rows (row t = o_t, a_t, r_t; each episode ends with one final-observation row).
    `relative_actions`: a_t is each joint's offset from its present position (`RELATIVE_JOINT_KEYS`)."""
    feats = observation_features(image_size, storage, cameras, include_env_state)
    if relative_actions:
        feats[ACTION] = _vector(RELATIVE_JOINT_KEYS)
    elif action_dim == len(JOINT_KEYS):
        feats[ACTION] = _vector(JOINT_KEYS)
    elif action_dim == len(ACTION_KEYS):
        feats[ACTION] = _vector(ACTION_KEYS)
    else:
        feats[ACTION] = _vector([f"a{i}" for i in range(action_dim)])
    feats[REWARD] = _scalar("float32")
    feats[DONE] = _scalar("bool")
    feats[TRUNCATED] = _scalar("bool")
    feats[SUCCESS] = _scalar("bool")
    feats[REWARD_SOURCE] = _scalar("int64")
    feats[IS_FINAL_OBS] = _scalar("bool")
    return feats


def features_for(kind: str, **kwargs) -> dict:
    """The feature set of a dataset kind by name (the CLIs' entry point)."""
    if kind == "reset_demos":
        return reset_demo_features(**kwargs)
    if kind == "goal_images":
        return goal_features(**kwargs)
    if kind == "replay":
        return replay_features(**kwargs)
    raise ValueError(f"dataset kind {kind!r} is unknown; use one of {KINDS}")


def camera_names(features: dict) -> tuple[str, ...]:
    return tuple(k[len(IMAGE_PREFIX):] for k, ft in features.items()
                 if k.startswith(IMAGE_PREFIX) and ft["dtype"] in ("image", "video"))
