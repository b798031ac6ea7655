"""Replay buffers that store every observation frame once (uint8 images, CHW) and transitions as frame
indices.

A transition is (obs frame, action, reward, next-obs frame, terminated, truncated, relabel). Consecutive
transitions of an episode share their frames, so a buffer holds about one observation per transition instead
of two, and images stay uint8 until a batch reaches the model. Frames and transitions live in two FIFO rings;
when the frame ring wraps, the transitions that point at the overwritten frame are dropped first, so no
transition ever reads a stale frame. The same class holds online data (`add_transition` / `add_episode`) and
prior data seeded from LeRobot datasets through the data layer (`from_prior`). `MixedSampler` draws RLPD's
symmetric batches.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature

from reboot_lerobot.data.prior import PriorData

FrameSpec = dict[str, tuple[tuple[int, ...], np.dtype]]
Generator = np.random.Generator | torch.Generator | None
_buffer_ids = itertools.count()


def frame_spec_from_features(input_features: Mapping[str, PolicyFeature]) -> FrameSpec:
    """Images -> uint8 (C, H, W); state-like features -> float32."""
    spec: FrameSpec = {}
    for key, feat in input_features.items():
        dtype = np.dtype(np.uint8) if feat.type is FeatureType.VISUAL else np.dtype(np.float32)
        spec[key] = (tuple(int(s) for s in feat.shape), dtype)
    return spec


def _draw(n: int, high: int, generator: Generator) -> np.ndarray:
    if isinstance(generator, torch.Generator):
        return torch.randint(high, (n,), generator=generator, device=generator.device).cpu().numpy()
    rng = generator if generator is not None else np.random.default_rng()
    return rng.integers(0, high, size=n)


class ReplayBuffer:
    """Frames stored once; `capacity` transitions, `frame_capacity` frames (default capacity + 1/16 slack)."""

    def __init__(
        self,
        capacity: int,
        frame_spec: FrameSpec,
        action_dim: int,
        frame_capacity: int | None = None,
    ):
        if capacity < 1:
            raise ValueError(f"capacity={capacity} must be >= 1")
        if not frame_spec:
            raise ValueError(
                "frame_spec is empty: give at least one observation key with its shape and dtype"
            )
        self.capacity = capacity
        self.frame_capacity = frame_capacity or capacity + max(capacity // 16, 2)
        if self.frame_capacity < 2:
            raise ValueError(f"frame_capacity={self.frame_capacity} must be >= 2")
        self.frame_spec = {k: (tuple(s), np.dtype(d)) for k, (s, d) in frame_spec.items()}
        self.action_dim = action_dim
        self.frames = {k: np.zeros((self.frame_capacity, *s), d) for k, (s, d) in self.frame_spec.items()}
        c = capacity
        self.obs_index = np.zeros(c, np.int64)
        self.next_obs_index = np.zeros(c, np.int64)
        self.actions = np.zeros((c, action_dim), np.float32)
        self.rewards = np.zeros(c, np.float32)
        self.terminated = np.zeros(c, bool)
        self.truncated = np.zeros(c, bool)
        self.relabel = np.zeros(c, bool)
        self.source = np.zeros(c, np.int64)
        self._t_start = 0  # oldest transition
        self._t_size = 0
        self._f_head = 0  # next frame slot to write
        self._f_size = 0
        self._chain_slot: int | None = None  # last next-obs frame of an episode still running
        # Which frame a slot holds: a per-buffer id and a write serial per slot, so that a score computed for
        # a frame (`FrameRewardCache`) is never read for the frame that later overwrites its slot.
        self.buffer_id = next(_buffer_ids)
        self.frame_serial = np.full(self.frame_capacity, -1, np.int64)
        self._next_serial = 0

    # ---- construction from prior data ----------------------------------------------------------------------
    @classmethod
    def from_features(
        cls, capacity: int, input_features: Mapping[str, PolicyFeature], action_dim: int, **kwargs: Any
    ) -> ReplayBuffer:
        return cls(capacity, frame_spec_from_features(input_features), action_dim, **kwargs)

    @classmethod
    def from_prior(cls, prior: PriorData, keys: list[str] | None = None) -> ReplayBuffer:
        """A buffer over `load_prior(...)` data: its frames and transitions as they are (no copy of frames
        already in the right dtype). Rows with `relabel=False` keep their frozen reward; `relabel=True` rows
        are relabelled by the learner's reward function at sample time. `keys` restricts the observation keys.
        """
        obs = {k: v for k, v in prior.observations.items() if keys is None or k in keys}
        if keys is not None and (missing := set(keys) - set(obs)):
            raise KeyError(
                f"prior data lacks observation keys {sorted(missing)}; it has {sorted(prior.observations)}"
            )
        n = len(prior.rewards)
        if n == 0:
            raise ValueError("prior data holds no transitions")
        _check_finite("prior", obs, prior.actions, prior.rewards)
        num_frames = len(next(iter(obs.values())))
        for name in ("obs_index", "next_obs_index"):
            idx = np.asarray(getattr(prior, name))
            if idx.min() < 0 or idx.max() >= num_frames:
                raise ValueError(f"prior.{name} points outside the {num_frames} frames")
        spec = {}
        for k, v in obs.items():
            if len(v) != num_frames:
                raise ValueError(f"prior.observations[{k!r}] has {len(v)} frames, expected {num_frames}")
            dtype = np.uint8 if v.ndim == 4 else np.float32
            if v.ndim == 4 and v.shape[1] != 3 and v.shape[-1] == 3:
                raise ValueError(f"prior.observations[{k!r}] looks HWC {v.shape[1:]}; images must be CHW")
            spec[k] = (v.shape[1:], np.dtype(dtype))
        buf = cls(n, spec, int(np.asarray(prior.actions).shape[1]), frame_capacity=num_frames)
        buf.frames = {k: np.ascontiguousarray(v, dtype=spec[k][1]) for k, v in obs.items()}
        buf.obs_index[:] = prior.obs_index
        buf.next_obs_index[:] = prior.next_obs_index
        buf.actions[:] = prior.actions
        buf.rewards[:] = np.asarray(prior.rewards).reshape(n)
        buf.terminated[:] = np.asarray(prior.terminated).reshape(n)
        buf.truncated[:] = np.asarray(prior.truncated).reshape(n)
        buf.relabel[:] = np.asarray(prior.relabel).reshape(n)
        buf.source[:] = np.asarray(prior.source).reshape(n)
        buf._t_size, buf._f_size, buf._f_head = n, num_frames, 0
        buf.frame_serial[:] = np.arange(num_frames)
        buf._next_serial = num_frames
        return buf

    # ---- writing -------------------------------------------------------------------------------------------
    def _check_frame(self, obs: Mapping[str, Any]) -> dict[str, np.ndarray]:
        out = {}
        for k, (shape, _dtype) in self.frame_spec.items():
            if k not in obs:
                raise KeyError(f"observation lacks key {k!r}; the buffer stores {sorted(self.frame_spec)}")
            v = np.asarray(obs[k])
            if v.shape != shape:
                raise ValueError(
                    f"observation[{k!r}] has shape {v.shape}, the buffer expects {shape} (images CHW)"
                )
            out[k] = v
        return out

    def _pop_oldest(self) -> None:
        self._t_start = (self._t_start + 1) % self.capacity
        self._t_size -= 1

    def _write_frame(self, frame: dict[str, np.ndarray]) -> int:
        slot = self._f_head
        if self._f_size == self.frame_capacity:  # overwriting the oldest frame: drop transitions that use it
            while self._t_size and slot in (
                self.obs_index[self._t_start],
                self.next_obs_index[self._t_start],
            ):
                self._pop_oldest()
            if self._chain_slot == slot:
                self._chain_slot = None
        else:
            self._f_size += 1
        for k, v in frame.items():
            self.frames[k][slot] = v
        self.frame_serial[slot] = self._next_serial
        self._next_serial += 1
        self._f_head = (slot + 1) % self.frame_capacity
        return slot

    def _write_transition(
        self, o: int, a: Any, r: float, n: int, term: bool, trunc: bool, relabel: bool
    ) -> None:
        if self._t_size == self.capacity:
            self._pop_oldest()
        i = (self._t_start + self._t_size) % self.capacity
        self.obs_index[i], self.next_obs_index[i] = o, n
        a = np.asarray(a, np.float32).reshape(-1)
        if a.shape[0] != self.action_dim:
            raise ValueError(f"action has {a.shape[0]} values, the buffer expects {self.action_dim}")
        self.actions[i] = a
        self.rewards[i], self.terminated[i], self.truncated[i], self.relabel[i] = r, term, trunc, relabel
        self.source[i] = 0
        self._t_size += 1

    def add_transition(
        self,
        obs: Mapping[str, Any],
        action: Any,
        reward: float,
        next_obs: Mapping[str, Any],
        terminated: bool,
        truncated: bool,
        relabel: bool = False,
    ) -> None:
        """Add one step. When `obs` equals the previous step's `next_obs` (same episode), its frame is
        reused."""
        obs_f, next_f = self._check_frame(obs), self._check_frame(next_obs)
        _check_finite("transition", obs_f, action, [reward])
        _check_finite("transition next", next_f, [], [])
        slot = self._chain_slot
        if slot is None or not all(np.array_equal(self.frames[k][slot], v) for k, v in obs_f.items()):
            slot = self._write_frame(obs_f)
        # overwrites the oldest frame, never `slot` (frame_capacity >= 2)
        next_slot = self._write_frame(next_f)
        self._write_transition(
            slot, action, float(reward), next_slot, bool(terminated), bool(truncated), relabel
        )
        self._chain_slot = None if (terminated or truncated) else next_slot

    def add_episode(
        self,
        observations: Mapping[str, np.ndarray],
        actions: np.ndarray,
        rewards: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        relabel: bool | np.ndarray = False,
    ) -> None:
        """Add a whole episode: `observations` hold T+1 frames (o_0..o_T), the rest T steps."""
        t = len(actions)
        lengths = {k: len(v) for k, v in observations.items()}
        if any(n != t + 1 for n in lengths.values()):
            raise ValueError(
                f"add_episode needs T+1={t + 1} observation frames per key for T actions; got {lengths}"
            )
        relabel = np.broadcast_to(np.asarray(relabel, bool), (t,))
        _check_finite("episode", observations, actions, rewards)  # before a single frame is written
        self._chain_slot = None
        prev = self._write_frame(self._check_frame({k: v[0] for k, v in observations.items()}))
        for i in range(t):
            nxt = self._write_frame(self._check_frame({k: v[i + 1] for k, v in observations.items()}))
            self._write_transition(
                prev,
                actions[i],
                float(rewards[i]),
                nxt,
                bool(terminated[i]),
                bool(truncated[i]),
                bool(relabel[i]),
            )
            prev = nxt
        self._chain_slot = None

    # ---- reading -------------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return self._t_size

    @property
    def keys(self) -> list[str]:
        return sorted(self.frame_spec)

    @property
    def nbytes(self) -> int:
        arrays = [*self.frames.values(), self.obs_index, self.next_obs_index, self.actions, self.rewards,
                  self.terminated, self.truncated, self.relabel, self.source]
        return int(sum(a.nbytes for a in arrays))

    def sample(self, n: int, generator: Generator = None) -> dict[str, Any]:
        """n transitions drawn uniformly with replacement, as CPU tensors (images stay uint8)."""
        if self._t_size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        pos = (self._t_start + _draw(n, self._t_size, generator)) % self.capacity
        return self.gather(pos)

    def gather(self, pos: np.ndarray) -> dict[str, Any]:
        oi, ni = self.obs_index[pos], self.next_obs_index[pos]
        return {
            "observations": {k: torch.from_numpy(f[oi]) for k, f in self.frames.items()},
            "next_observations": {k: torch.from_numpy(f[ni]) for k, f in self.frames.items()},
            "actions": torch.from_numpy(self.actions[pos]),
            "rewards": torch.from_numpy(self.rewards[pos]),
            "terminated": torch.from_numpy(self.terminated[pos]),
            "truncated": torch.from_numpy(self.truncated[pos]),
            "relabel": torch.from_numpy(self.relabel[pos]),
            "source": torch.from_numpy(self.source[pos]),
            # which frame each next observation is (for `FrameRewardCache`)
            "buffer_id": torch.full((len(pos),), self.buffer_id, dtype=torch.int64),
            "next_frame": torch.from_numpy(ni),
            "next_frame_serial": torch.from_numpy(self.frame_serial[ni]),
        }


def _check_finite(what: str, observations: Mapping[str, Any], actions: Any, rewards: Any) -> None:
    """Non-finite values never enter a buffer: one NaN reward turns every weight NaN a few updates later."""
    from reboot_lerobot.checks import check_finite, check_finite_mapping

    check_finite_mapping(f"{what} observations", observations)
    check_finite(f"{what} actions", actions)
    check_finite(f"{what} rewards", rewards)


def symmetric_layout(n: int, minibatches: int, prior_fraction: float) -> np.ndarray:
    """Which rows of an `n`-row draw are prior rows (bool), so that every contiguous minibatch is mixed.

    RLPD interleaves its two sources row by row before cutting the UTD minibatches, so each critic minibatch
    and the actor's (the last one) holds `prior_fraction` of prior rows. Here each minibatch of n/minibatches
    rows gets round-robin prior counts (cumulative rounding: the total is round(n * prior_fraction) and each
    minibatch is within one row of its share), spread evenly inside the minibatch.
    """
    if minibatches < 1 or n % minibatches:
        raise ValueError(
            f"a draw of {n} rows does not split into minibatches={minibatches} equal minibatches"
        )
    size = n // minibatches
    cum = np.floor(np.arange(minibatches + 1) * size * prior_fraction + 0.5).astype(np.int64)
    layout = np.zeros(n, bool)
    for i, k in enumerate(np.diff(cum)):
        if k:
            layout[i * size + (np.arange(k) * size) // k] = True
    return layout


class MixedSampler:
    """RLPD's symmetric sampling: every minibatch is `prior_fraction` prior rows, the rest online,
    interleaved.

    `sample(n, minibatches=utd)` lays the rows out so that each of the `minibatches` contiguous slices the
    learner cuts (its UTD critic steps, then the actor on the last one) is itself half prior, half online, as
    RLPD's interleaved `combine` does; the whole draw alone being half prior is not enough. `prior=None`, an
    empty prior buffer or `prior_fraction=0` give plain online sampling (RLPD from scratch). Batches carry
    `is_prior`.
    """

    def __init__(self, online: ReplayBuffer, prior: ReplayBuffer | None = None, prior_fraction: float = 0.5):
        if not 0.0 <= prior_fraction <= 1.0:
            raise ValueError(f"prior_fraction={prior_fraction} must be in [0, 1]")
        if prior is not None and len(prior) and prior.keys != online.keys:
            raise ValueError(f"prior buffer keys {prior.keys} differ from online buffer keys {online.keys}")
        if prior is not None and prior.action_dim != online.action_dim:
            raise ValueError(f"prior action_dim {prior.action_dim} != online action_dim {online.action_dim}")
        self.online, self.prior = online, prior
        self.prior_fraction = prior_fraction if prior is not None and len(prior) else 0.0

    def sample(self, n: int, generator: Generator = None, minibatches: int = 1) -> dict[str, Any]:
        is_prior = symmetric_layout(n, minibatches, self.prior_fraction)
        n_prior = int(is_prior.sum())
        if n - n_prior and not len(self.online):
            raise ValueError("the online buffer is empty; collect some steps before sampling online rows")
        if n_prior == 0:
            batch = self.online.sample(n, generator)
        elif n_prior == n:
            batch = self.prior.sample(n, generator)
        else:
            mask = torch.from_numpy(is_prior)
            batch = _interleave(
                self.prior.sample(n_prior, generator), self.online.sample(n - n_prior, generator), mask
            )
        batch["is_prior"] = torch.from_numpy(is_prior)
        return batch


def _interleave(prior: dict[str, Any], online: dict[str, Any], is_prior: torch.Tensor) -> dict[str, Any]:
    """One batch with the prior rows where `is_prior` is set and the online rows elsewhere, each in draw
    order: one copy of every row into its place (a concatenation followed by a reordering would copy each row
    twice)."""
    def place(p: torch.Tensor, o: torch.Tensor) -> torch.Tensor:
        out = torch.empty((len(is_prior), *p.shape[1:]), dtype=p.dtype)
        out[is_prior], out[~is_prior] = p, o
        return out

    return {
        k: (
            {kk: place(vv, online[k][kk]) for kk, vv in v.items()}
            if isinstance(v, dict)
            else place(v, online[k])
        )
        for k, v in prior.items()
    }
