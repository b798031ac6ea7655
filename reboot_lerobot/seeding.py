"""One seed per run, one independent random stream per consumer, each generator on the device it draws on.

A run's `seed` fans out into named streams (exploration, learner, DrQ shifts, VICE, ...), so adding draws to
one consumer never shifts the numbers another sees, and the streams are never the same sequence. A torch
generator lives on the device of the tensors it fills: CUDA kernels take only CUDA generators, CPU ones only
CPU generators.
"""

from __future__ import annotations

import logging
import zlib

import numpy as np
import torch

logger = logging.getLogger(__name__)


def stream_seed(seed: int, stream: str) -> int:
    """A 63-bit seed for `stream`, derived from the run's `seed` (stable across Python processes and
    versions)."""
    state = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, zlib.crc32(stream.encode())]).generate_state(2)
    return int((int(state[0]) << 31) ^ int(state[1])) & ((1 << 63) - 1)


def torch_generator(seed: int | None, stream: str, device: str | torch.device = "cpu") -> torch.Generator:
    """A torch generator for `stream` on `device`; `seed=None` gives a nondeterministic one."""
    gen = torch.Generator(device=torch.device(device))
    if seed is None:
        gen.seed()
    else:
        gen.manual_seed(stream_seed(seed, stream))
    return gen


def restore_generator(generator: torch.Generator, state: torch.Tensor | None, stream: str) -> None:
    """Resume a stream from a checkpoint; a state saved for another device or torch version (a checkpoint from
    before the streams moved onto the policy's device) keeps the fresh seed instead, with a warning."""
    if state is None:
        return
    try:
        generator.set_state(state)
    except (RuntimeError, TypeError, ValueError) as e:
        logger.warning(
            "random stream %r not restored from the checkpoint (%s); it continues from its seed", stream, e
        )


def numpy_rng(seed: int, stream: str) -> np.random.Generator:
    return np.random.default_rng(stream_seed(seed, stream))


def continued_seed(seed: int, done: int, stream: str) -> int:
    """The seed of `stream` for a command that goes on where `done` episodes already on disk left off.

    `seed` itself when nothing is on disk, so a new run draws exactly what it always drew; otherwise a seed
    derived from (seed, done, stream), so a re-run of a recording command, or a resume whose saved random
    state is older than its data, never replays the draws that produced the episodes already there."""
    return int(seed) if done == 0 else stream_seed(seed, f"{stream}@{int(done)}")


__all__ = ["continued_seed", "numpy_rng", "restore_generator", "stream_seed", "torch_generator"]
