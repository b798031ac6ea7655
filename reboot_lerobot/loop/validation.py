"""Checks at the door: an episode from a peer or the robot, data entering a buffer, a loss before it is
applied.

One NaN reward or inf action that reaches a buffer makes every weight NaN a few updates later (and a
checkpoint then saves them), so values are checked where they come in, and each error names the key and what
is wrong.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from reboot_lerobot.checks import check_finite, check_finite_mapping  # noqa: F401  (re-exported)
from reboot_lerobot.loop.episode import Episode


class InvalidEpisode(ValueError):
    """An episode that does not match what the learner's buffers and replay dataset hold."""


@dataclass(frozen=True)
class EpisodeSpec:
    """What one in-hand episode must look like: frame keys with shape and dtype (images HWC uint8), the action
    size and bounds, and the longest episode."""

    frames: dict[str, tuple[tuple[int, ...], np.dtype]]
    action_dim: int
    max_steps: int
    action_low: np.ndarray | None = None
    action_high: np.ndarray | None = None
    action_tolerance: float = 1e-3

    @classmethod
    def from_features(cls, features: Mapping[str, Mapping[str, Any]], max_steps: int,
                      action_low: Any = None, action_high: Any = None) -> EpisodeSpec:
        """From a LeRobot feature dict (the replay dataset's): every `observation.*` key is a frame key."""
        frames = {}
        for key, ft in features.items():
            if key.startswith("observation."):
                dtype = np.uint8 if ft["dtype"] in ("image", "video") else ft["dtype"]
                frames[key] = (tuple(int(s) for s in ft["shape"]), np.dtype(dtype))
        action_dim = int(features["action"]["shape"][0])
        low = None if action_low is None else np.asarray(action_low, np.float64)
        high = None if action_high is None else np.asarray(action_high, np.float64)
        return cls(frames, action_dim, int(max_steps), low, high)

    @property
    def max_bytes(self) -> int:
        """The largest honest wire message for one episode, plus room for the header."""
        per_frame = sum(int(np.prod(shape)) * dtype.itemsize for shape, dtype in self.frames.values())
        per_step = self.action_dim * 4 + 3
        return (self.max_steps + 1) * per_frame + self.max_steps * per_step + 64 * 1024


def validate_episode(episode: Episode, spec: EpisodeSpec, fewer_keys: bool = False) -> None:
    """Raise `InvalidEpisode` naming the first thing that is wrong: counts, keys, shapes, dtypes, finite
    values, action bounds, done flags. `fewer_keys`: frames may lack keys of the spec (an evaluation episode
    renders only the cameras the policy reads, and is summarised, never stored)."""
    n = episode.num_steps
    if not 1 <= n <= spec.max_steps:
        raise InvalidEpisode(f"{n} steps; an episode has 1 to episode_steps={spec.max_steps}")
    if len(episode.frames) != n + 1:
        raise InvalidEpisode(f"{len(episode.frames)} frames for {n} steps; it needs {n + 1} (o_0..o_T)")
    for name in ("terminated", "truncated", "success"):
        flags = getattr(episode, name)
        if len(flags) != n or not all(isinstance(f, bool | np.bool_) for f in flags):
            raise InvalidEpisode(f"{name} needs {n} booleans, got {len(flags)}")
    for t, frame in enumerate(episode.frames):
        if set(frame) != set(spec.frames) and not (fewer_keys and set(frame) <= set(spec.frames)):
            raise InvalidEpisode(f"frame {t} has keys {sorted(frame)}; expected {sorted(spec.frames)}")
        for key, (shape, dtype) in spec.frames.items():
            if key not in frame:
                continue
            v = frame[key]
            if not isinstance(v, np.ndarray) or v.shape != shape or v.dtype != dtype:
                got = (getattr(v, "shape", None), getattr(v, "dtype", type(v).__name__))
                raise InvalidEpisode(f"frame {t} {key!r} is {got}; expected shape {shape} dtype {dtype}")
            if dtype.kind == "f" and not np.isfinite(v).all():
                raise InvalidEpisode(f"frame {t} {key!r} holds non-finite values")
    actions = np.asarray(episode.actions)
    if actions.shape != (n, spec.action_dim) or actions.dtype.kind != "f":
        raise InvalidEpisode(
            f"actions are {actions.shape} {actions.dtype}; expected ({n}, {spec.action_dim}) float"
        )
    if not np.isfinite(actions).all():
        raise InvalidEpisode("actions hold non-finite values")
    tol = spec.action_tolerance
    if spec.action_low is not None and (actions < spec.action_low - tol).any():
        raise InvalidEpisode("actions fall below the joint lower limits")
    if spec.action_high is not None and (actions > spec.action_high + tol).any():
        raise InvalidEpisode("actions exceed the joint upper limits")
    term, trunc = np.asarray(episode.terminated, bool), np.asarray(episode.truncated, bool)
    if (term[:-1] | trunc[:-1]).any() or (term & trunc).any() or not (term[-1] or trunc[-1]):
        raise InvalidEpisode("done flags are inconsistent: only the last step ends the episode, terminated "
                             "(a drop) or truncated (the time limit), not both")
    if bool(episode.dropped) != bool(term[-1]):
        raise InvalidEpisode(
            f"dropped={episode.dropped} disagrees with the last step's terminated={term[-1]}"
        )
    if math.isinf(float(episode.final_angle_deg)):
        raise InvalidEpisode("final_angle_deg is infinite")
