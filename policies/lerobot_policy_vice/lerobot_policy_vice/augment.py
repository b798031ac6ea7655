"""DrQ random shift: replicate-pad by `pad` pixels, then crop back at a random integer offset per sample."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def random_shift(images: Tensor, pad: int = 4, generator: torch.Generator | None = None) -> Tensor:
    """Shift each image of a float (N, C, H, W) batch by up to +-pad pixels (edges replicated)."""
    if pad <= 0:
        return images
    n, _, h, w = images.shape
    padded = F.pad(images, (pad, pad, pad, pad), mode="replicate")
    dev = images.device
    gen_dev = generator.device if generator is not None else dev  # draws happen where the generator lives
    offsets = torch.randint(0, 2 * pad + 1, (n, 2), generator=generator, device=gen_dev).to(dev)
    rows = (
        (offsets[:, 0:1] + torch.arange(h, device=dev))
        .view(n, 1, h, 1)
        .expand(-1, padded.shape[1], -1, w + 2 * pad)
    )
    shifted = padded.gather(2, rows)
    cols = (offsets[:, 1:2] + torch.arange(w, device=dev)).view(n, 1, 1, w).expand(-1, padded.shape[1], h, -1)
    return shifted.gather(3, cols)
