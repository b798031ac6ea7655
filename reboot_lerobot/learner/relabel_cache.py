"""Each stored frame scored once per classifier version, instead of once per draw.

VICE relabels the next observation of every online and same-object prior row of every update (4 x 256 rows per
environment step at UTD 4), but the classifier only changes once per episode. Between two classifier steps the
reward of a frame is a function of the frame alone, so a score computed for it is exact until the next step;
the frames of one episode are drawn many times over. `FrameRewardCache` keeps, per replay buffer, the score of
each frame slot with the classifier version and the frame's write serial it was computed for, and sends only
the frames it has no current score for through the classifier (each once, however often the batch holds it). A
slot the ring buffer overwrites has a new serial, so its old score is never read; a classifier step bumps the
version, so no score outlives the classifier that gave it. Rewards are the uncached ones, bit for bit up to
the classifier's batch composition (the frames go through it in different chunks).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

RewardFn = Callable[[dict[str, np.ndarray]], np.ndarray]


class _Table:
    """Scores of one buffer's frame slots: the score, the serial of the frame it is for, the version it is
    from."""

    def __init__(self, size: int):
        self.score = np.zeros(size, np.float32)
        self.serial = np.full(size, -1, np.int64)
        self.version = np.full(size, -1, np.int64)

    def grow(self, size: int) -> None:
        if size <= len(self.score):
            return
        size = max(size, 2 * len(self.score))
        old = len(self.score)
        for name, fill in (("score", 0), ("serial", -1), ("version", -1)):
            arr = getattr(self, name)
            new = np.full(size, fill, arr.dtype)
            new[:old] = arr
            setattr(self, name, new)


class FrameRewardCache:
    """`reward_fn` over next-observation frames, memoised per (buffer, frame slot, frame serial, version).

    `version()` must change whenever `reward_fn` could score a frame differently (every classifier step, every
    load of weights). Batches must carry `buffer_id`, `next_frame` and `next_frame_serial` (what
    `ReplayBuffer.gather` adds); `rewards_of_rows` falls back to scoring every row when they are missing.
    """

    def __init__(self, reward_fn: RewardFn, version: Callable[[], int]):
        self.reward_fn = reward_fn
        self.version = version
        self._tables: dict[int, _Table] = {}
        self.hits = 0
        self.misses = 0

    def __call__(self, next_obs: dict[str, np.ndarray]) -> np.ndarray:
        """Uncached scoring (rows without frame references)."""
        return self.reward_fn(next_obs)

    def rewards_of_rows(self, batch: dict[str, Any], rows: np.ndarray) -> np.ndarray:
        """Rewards of `rows` of `batch` (by their next observations), scoring only frames without a current
        score."""
        if not all(k in batch for k in ("buffer_id", "next_frame", "next_frame_serial")):
            return self.reward_fn({k: v[rows].numpy() for k, v in batch["next_observations"].items()})
        version = int(self.version())
        buffer_id = batch["buffer_id"].numpy()[rows]
        slot = batch["next_frame"].numpy()[rows]
        serial = batch["next_frame_serial"].numpy()[rows]
        out = np.empty(len(rows), np.float32)
        for b in np.unique(buffer_id):
            sel = np.flatnonzero(buffer_id == b)
            table = self._tables.setdefault(int(b), _Table(1024))
            table.grow(int(slot[sel].max()) + 1)
            s = slot[sel]
            fresh = (table.version[s] == version) & (table.serial[s] == serial[sel])
            stale = sel[~fresh]
            scored = 0
            if len(stale):
                # each stale frame once, even when the batch draws it several times
                uniq, first = np.unique(slot[stale], return_index=True)
                pick = rows[stale[first]]
                scores = np.asarray(
                    self.reward_fn({k: v[pick].numpy() for k, v in batch["next_observations"].items()}),
                    np.float32,
                ).reshape(-1)
                if scores.shape[0] != len(uniq):
                    raise ValueError(
                        f"reward_fn returned {scores.shape[0]} rewards for {len(uniq)} observations"
                    )
                table.score[uniq], table.serial[uniq], table.version[uniq] = (
                    scores,
                    serial[stale[first]],
                    version,
                )
                scored = len(uniq)
            self.misses += scored
            self.hits += len(sel) - scored
            out[sel] = table.score[s]
        return out

    def stats(self) -> dict[str, float]:
        """Rows answered from the cache vs frames scored, since the start (for the loop's metrics)."""
        total = self.hits + self.misses
        return {"relabel/cache_hit_rate": self.hits / total if total else 0.0,
                "relabel/frames_scored": float(self.misses)}
