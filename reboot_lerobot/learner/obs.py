"""Gymnasium observations -> the dataset keys that buffers, VICE and RLPD share (docs/interfaces.md).

`pixels` (one HWC image, or a dict of cameras) -> `observation.images.<camera>` uint8 CHW; `agent_pos` ->
`observation.state`; `object_state` / `environment_state` -> `observation.environment_state`; a flat Box
observation -> `observation.state`. Any other image-shaped uint8 entry of a Dict space becomes a camera named
after its key, any other 1-D entry is appended to `observation.state` (sorted by key).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.utils.constants import OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

_ENV_KEYS = ("object_state", "environment_state")


def _is_image(space: gym.Space) -> bool:
    return isinstance(space, gym.spaces.Box) and space.dtype == np.uint8 and len(space.shape) == 3


def _flat_entries(space: gym.Space) -> list[tuple[str, tuple[str, ...], gym.Space]]:
    """(dataset key, path into the observation, leaf space) for every leaf, in a stable order."""
    if isinstance(space, gym.spaces.Box):
        if _is_image(space):
            return [(f"{OBS_IMAGES}.pixels", (), space)]
        return [(OBS_STATE, (), space)]
    if not isinstance(space, gym.spaces.Dict):
        raise TypeError(f"observation space {space} is not a Box or a Dict of Boxes")
    out: list[tuple[str, tuple[str, ...], gym.Space]] = []
    for key in sorted(space.spaces):
        sub = space.spaces[key]
        if key == "pixels" and isinstance(sub, gym.spaces.Dict):
            out += [(f"{OBS_IMAGES}.{cam}", ("pixels", cam), sub.spaces[cam]) for cam in sorted(sub.spaces)]
        elif _is_image(sub):
            out.append((f"{OBS_IMAGES}.{key}", (key,), sub))
        elif key in _ENV_KEYS:
            out.append((OBS_ENV_STATE, (key,), sub))
        elif isinstance(sub, gym.spaces.Box) and len(sub.shape) == 1:
            out.append((OBS_STATE, (key,), sub))
        else:
            raise TypeError(f"observation entry {key!r} ({sub}) is neither an image nor a 1-D Box")
    # agent_pos leads observation.state, then the other 1-D entries by key
    out.sort(key=lambda e: (e[0], e[1] != ("agent_pos",), e[1]))
    return out


def features_from_space(space: gym.Space) -> dict[str, PolicyFeature]:
    """LeRobot input features for a Box or Dict(Box, image) observation space (images as CHW)."""
    feats: dict[str, PolicyFeature] = {}
    dims: dict[str, int] = {}
    for key, _, sub in _flat_entries(space):
        if key.startswith(OBS_IMAGES):
            h, w, c = sub.shape
            feats[key] = PolicyFeature(type=FeatureType.VISUAL, shape=(c, h, w))
        else:
            dims[key] = dims.get(key, 0) + int(np.prod(sub.shape))
            kind = FeatureType.ENV if key == OBS_ENV_STATE else FeatureType.STATE
            feats[key] = PolicyFeature(type=kind, shape=(dims[key],))
    return feats


def gym_obs_to_frame(obs: Any, space: gym.Space) -> dict[str, np.ndarray]:
    """One observation (no batch dim) -> {dataset key: array}; images uint8 CHW, vectors float32."""
    parts: dict[str, list[np.ndarray]] = {}
    for key, path, _ in _flat_entries(space):
        value = obs
        for p in path:
            value = value[p]
        value = np.asarray(value)
        if key.startswith(OBS_IMAGES):
            parts[key] = [np.ascontiguousarray(value.transpose(2, 0, 1), dtype=np.uint8)]
        else:
            parts.setdefault(key, []).append(value.astype(np.float32).reshape(-1))
    return {k: v[0] if len(v) == 1 else np.concatenate(v) for k, v in parts.items()}


def gym_obs_to_batch(obs: Any, space: gym.Space) -> dict[str, np.ndarray]:
    """One observation -> a batch of one: {key: (1, ...)}."""
    return {k: v[None] for k, v in gym_obs_to_frame(obs, space).items()}
