"""Eq. (2) piece by piece against hand-computed values: smoothing, mixup targets, mixed BCE, gradient
penalty."""

from __future__ import annotations

import math

import pytest
import torch
from lerobot_policy_vice import LABEL_KEY, ViceConfig, ViceRewardModel
from lerobot_policy_vice.augment import random_shift
from lerobot_policy_vice.losses import (
    goal_log_prob,
    gradient_penalty,
    mixup,
    mixup_bce,
    sample_mixup,
    smooth_labels,
)
from torch import nn


def _bce(z: float, y: float) -> float:
    p = 1.0 / (1.0 + math.exp(-z))
    return -(y * math.log(p) + (1.0 - y) * math.log(1.0 - p))


def test_label_smoothing_gives_point9_and_point1():
    out = smooth_labels(torch.tensor([1.0, 0.0, 1.0]), 0.2)
    assert torch.allclose(out, torch.tensor([0.9, 0.1, 0.9]))


def test_mixup_targets_and_mixed_bce_match_hand_computation():
    lam, perm = 0.3, torch.tensor([1, 0, 3, 2])
    x = torch.tensor([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0]])
    mixed = mixup(x, lam, perm)
    assert torch.allclose(mixed[0], torch.tensor([0.3 * 1 + 0.7 * 3, 0.3 * 2 + 0.7 * 4]))
    assert torch.allclose(mixed[3], torch.tensor([0.3 * 7 + 0.7 * 5, 0.3 * 8 + 0.7 * 6]))

    targets = smooth_labels(torch.tensor([1.0, 0.0, 1.0, 0.0]), 0.2)  # 0.9 0.1 0.9 0.1
    logits = torch.tensor([0.5, -1.0, 2.0, 0.0])
    # Per sample: lam * BCE(z, y_i) + (1 - lam) * BCE(z, y_perm(i)); here every pair mixes a goal and a
    # non-goal.
    ys, yp = [0.9, 0.1, 0.9, 0.1], [0.1, 0.9, 0.1, 0.9]
    expected = sum(0.3 * _bce(z, a) + 0.7 * _bce(z, b) for z, a, b in zip(logits.tolist(), ys, yp)) / 4
    assert mixup_bce(logits, targets, lam, perm).item() == pytest.approx(expected, rel=1e-6)
    # Mixed BCE equals plain BCE against the mixed soft target (BCE is linear in the target).
    soft = mixup(targets, lam, perm)
    plain = torch.nn.functional.binary_cross_entropy_with_logits(logits, soft)
    assert mixup_bce(logits, targets, lam, perm).item() == pytest.approx(plain.item(), rel=1e-6)


def test_sample_mixup_is_seeded_and_alpha_zero_disables_it():
    a = sample_mixup(8, 1.0, torch.Generator().manual_seed(3))
    b = sample_mixup(8, 1.0, torch.Generator().manual_seed(3))
    assert a[0] == b[0] and torch.equal(a[1], b[1])
    assert 0.0 < a[0] < 1.0 and sorted(a[1].tolist()) == list(range(8))
    lam, perm = sample_mixup(5, 0.0)
    assert lam == 1.0 and torch.equal(perm, torch.arange(5))
    g = torch.Generator().manual_seed(0)
    lams = torch.tensor([sample_mixup(2, 1.0, g)[0] for _ in range(4000)])
    assert lams.mean().item() == pytest.approx(0.5, abs=0.03)  # Beta(1, 1) = U(0, 1)
    assert lams.var().item() == pytest.approx(1 / 12, abs=0.01)


def test_gradient_penalty_linear_head():
    head = nn.Linear(2, 1)
    with torch.no_grad():
        head.weight.copy_(torch.tensor([[3.0, 4.0]]))  # ||grad|| = 5 everywhere
        head.bias.zero_()
    penalty, logits = gradient_penalty(head, torch.randn(6, 2))
    assert penalty.item() == pytest.approx((5.0 - 1.0) ** 2)
    assert logits.shape == (6, 1)
    penalty.backward()  # the penalty trains the head: d/dw (||w|| - 1)^2 = 2 (||w|| - 1) w / ||w||
    assert torch.allclose(head.weight.grad, torch.tensor([[2 * 4 * 3 / 5, 2 * 4 * 4 / 5]]))


def test_gradient_penalty_two_layer_leaky_head_by_hand():
    head = nn.Sequential(nn.Linear(2, 2), nn.LeakyReLU(0.01), nn.Linear(2, 1))
    with torch.no_grad():
        head[0].weight.copy_(torch.tensor([[1.0, 0.0], [0.0, 2.0]]))
        head[0].bias.zero_()
        head[2].weight.copy_(torch.tensor([[1.0, 1.0]]))
        head[2].bias.zero_()
    x = torch.tensor([[1.0, 1.0], [-1.0, 1.0]])
    # sample 0: both units active -> grad = (1, 2), norm sqrt(5); sample 1: unit 0 leaky -> grad = (0.01, 2).
    expected = ((math.sqrt(5) - 1) ** 2 + (math.sqrt(0.01**2 + 4) - 1) ** 2) / 2
    penalty, _ = gradient_penalty(head, x)
    assert penalty.item() == pytest.approx(expected, rel=1e-6)


def test_log_sigmoid_reward_is_stable_at_large_logits():
    z = torch.tensor([-1e4, -100.0, 0.0, 100.0, 1e4])
    r = goal_log_prob(z)
    assert torch.isfinite(r).all()
    assert r[0].item() == pytest.approx(-1e4) and r[1].item() == pytest.approx(-100.0)
    assert r[2].item() == pytest.approx(-math.log(2)) and r[4].item() == 0.0
    assert (r <= 0).all()


def test_random_shift_crops_the_replicate_padded_image():
    img = torch.arange(2 * 3 * 8 * 8, dtype=torch.float32).view(2, 3, 8, 8)
    assert torch.equal(random_shift(img, pad=0), img)
    out = random_shift(img, pad=2, generator=torch.Generator().manual_seed(0))
    padded = torch.nn.functional.pad(img, (2, 2, 2, 2), mode="replicate")
    for i in range(2):
        crops = [padded[i, :, dy : dy + 8, dx : dx + 8] for dy in range(5) for dx in range(5)]
        assert any(torch.equal(out[i], c) for c in crops)


def test_policy_forward_equals_eq2_assembled_by_hand():
    """The policy's loss = mixed BCE on smoothed targets + 10 * penalty, with lam and perm fixed (eval: no
    dropout)."""
    torch.manual_seed(0)
    cfg = ViceConfig(cameras=["overhead"], image_size=32, width_mult=0.25, hidden_dim=16, device="cpu")
    policy = ViceRewardModel(cfg).eval()
    images = torch.randint(0, 256, (4, 3, 32, 32), dtype=torch.uint8)
    labels = torch.tensor([1.0, 1.0, 0.0, 0.0])
    batch = {"observation.images.overhead": images, LABEL_KEY: labels}
    lam, perm = 0.25, torch.tensor([2, 3, 0, 1])
    loss, info = policy(batch, lam=lam, perm=perm)

    emb = policy.embed(batch).detach()
    mixed = (lam * emb + (1 - lam) * emb[perm]).requires_grad_(True)
    logits = policy.head(mixed).squeeze(-1)
    (grad,) = torch.autograd.grad(logits.sum(), mixed)
    gp = ((grad.norm(dim=1) - 1) ** 2).mean().item()
    y = [0.9, 0.9, 0.1, 0.1]
    bce = (
        sum(lam * _bce(z, y[i]) + (1 - lam) * _bce(z, y[perm[i]]) for i, z in enumerate(logits.tolist())) / 4
    )
    assert info["bce"] == pytest.approx(bce, rel=1e-5)
    assert info["gradient_penalty"] == pytest.approx(gp, rel=1e-5)
    assert loss.item() == pytest.approx(bce + 10.0 * gp, rel=1e-5)
    assert info["mixup_lambda"] == lam
