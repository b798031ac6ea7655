"""The pieces of the regularised VICE discriminator loss, eq. (2) of the REBOOT paper.

    L(x) = lam * BCE(D(x_mix), y) + (1 - lam) * BCE(D(x_mix), y[perm]) + alpha * (||grad_x D(x_mix)|| - 1)^2

with x_mix = lam * x + (1 - lam) * x[perm], lam ~ Beta(mixup_alpha, mixup_alpha), smoothed labels and alpha
= 10. Each piece is a pure function so the tests can check it against hand-computed values.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor


def smooth_labels(labels: Tensor, smoothing: float) -> Tensor:
    """Two-class label smoothing: 1 -> 1 - s/2, 0 -> s/2 (0.9 / 0.1 for s = 0.2)."""
    return labels * (1.0 - smoothing) + 0.5 * smoothing


def sample_mixup(
    batch_size: int,
    alpha: float,
    generator: torch.Generator | None = None,
    device: torch.device | str = "cpu",
) -> tuple[float, Tensor]:
    """One mixing weight lam ~ Beta(alpha, alpha) for the batch and the partner permutation.

    alpha = 0 turns mixup off (lam = 1, identity permutation).
    """
    if alpha <= 0:
        return 1.0, torch.arange(batch_size, device=device)
    # Beta(a, a) from two Gammas, drawn with the caller's generator so a seed fixes lam exactly.
    gen_dev = generator.device if generator is not None else "cpu"  # a CUDA generator only fills CUDA tensors
    shape = torch.full((2,), float(alpha), device=gen_dev)
    g = (
        torch._standard_gamma(shape, generator=generator)
        if generator is not None
        else torch._standard_gamma(shape)
    )
    lam = float(g[0] / (g[0] + g[1]))
    perm = torch.randperm(batch_size, generator=generator, device=gen_dev).to(device)
    return lam, perm


def mixup(x: Tensor, lam: float, perm: Tensor) -> Tensor:
    return lam * x + (1.0 - lam) * x[perm]


def mixup_bce(logits: Tensor, targets: Tensor, lam: float, perm: Tensor) -> Tensor:
    """lam * BCE(logits, y) + (1 - lam) * BCE(logits, y[perm]), each the batch mean."""
    logits = logits.reshape(-1)
    targets = targets.reshape(-1).to(logits.dtype)
    loss_a = F.binary_cross_entropy_with_logits(logits, targets)
    loss_b = F.binary_cross_entropy_with_logits(logits, targets[perm])
    return lam * loss_a + (1.0 - lam) * loss_b


def gradient_penalty(head: Callable[[Tensor], Tensor], inputs: Tensor) -> tuple[Tensor, Tensor]:
    """mean over samples of (||d head(x_i) / d x_i||_2 - 1)^2, and the logits head(inputs).

    `head` must treat samples independently (no BatchNorm), so the gradient of the summed logits with respect
    to the batch is the per-sample gradient. The graph is kept so the penalty trains the head.
    """
    if not inputs.requires_grad:
        inputs = inputs.detach().requires_grad_(True)
    logits = head(inputs)
    (grad,) = torch.autograd.grad(logits.sum(), inputs, create_graph=True)
    norms = grad.flatten(1).norm(2, dim=1)
    return ((norms - 1.0) ** 2).mean(), logits


def goal_log_prob(logits: Tensor) -> Tensor:
    """log p(goal | o) = log sigmoid(logit), finite for any logit (no exp overflow, no log(0))."""
    return F.logsigmoid(logits)
