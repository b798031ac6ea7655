"""Observation batches (dict of arrays, images uint8 channels first) -> torch chunks for the classifier."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence

import numpy as np
import torch
from torch import Tensor


def batch_length(batch: Mapping[str, np.ndarray | Tensor], keys: Sequence[str]) -> int:
    missing = [k for k in keys if k not in batch]
    if missing:
        raise KeyError(
            f"observation batch lacks {missing}; it has {sorted(batch)}. The classifier reads {list(keys)}."
        )
    sizes = {k: len(batch[k]) for k in keys}
    if len(set(sizes.values())) != 1:
        raise ValueError(f"observation batch keys have different lengths: {sizes}")
    return next(iter(sizes.values()))


def to_tensor(x: np.ndarray | Tensor) -> Tensor:
    if isinstance(x, Tensor):
        return x
    return torch.from_numpy(np.ascontiguousarray(x))


def select(
    batch: Mapping[str, np.ndarray | Tensor], keys: Sequence[str], index=slice(None)
) -> dict[str, Tensor]:
    return {k: to_tensor(batch[k][index]) for k in keys}


def iter_chunks(
    batch: Mapping[str, np.ndarray | Tensor], keys: Sequence[str], chunk_size: int
) -> Iterator[dict[str, Tensor]]:
    """Consecutive slices of at most `chunk_size` rows; no copy for numpy inputs beyond the slice."""
    if chunk_size < 1:
        raise ValueError(f"batch_size={chunk_size} must be >= 1")
    n = batch_length(batch, keys)
    for start in range(0, n, chunk_size):
        yield select(batch, keys, slice(start, start + chunk_size))


def concat_labelled(
    goal: Mapping[str, np.ndarray | Tensor], replay: Mapping[str, np.ndarray | Tensor], keys: Sequence[str]
) -> dict[str, Tensor]:
    """Goals (label 1) followed by replay observations (label 0), as one training batch."""
    n_goal, n_replay = batch_length(goal, keys), batch_length(replay, keys)
    if n_goal == 0 or n_replay == 0:
        raise ValueError(
            f"VICE update needs goals and replay samples; got {n_goal} goals and {n_replay} replay."
        )
    out: dict[str, Tensor] = {}
    for k in keys:
        a, b = to_tensor(goal[k]), to_tensor(replay[k])
        if a.dtype != b.dtype:  # mixed uint8 / float inputs: bring both to float [0, 1]
            a = a.float() / 255.0 if a.dtype == torch.uint8 else a.float()
            b = b.float() / 255.0 if b.dtype == torch.uint8 else b.float()
        out[k] = torch.cat([a, b])
    out["vice.label"] = torch.cat([torch.ones(n_goal), torch.zeros(n_replay)])
    return out
