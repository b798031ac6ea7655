"""RLPD's losses as pure functions of tensors (ikostrikov/rlpd `sac_learner.py` semantics).

Kept apart from the modules so that tests can check them against hand-written references on fixed tensors.
"""

from __future__ import annotations

import torch
from torch import Tensor


def sample_target_members(num_critics: int, num_min_qs: int, generator: torch.Generator | None) -> Tensor:
    """The critic members whose min forms the target: `num_min_qs` of `num_critics`, without replacement."""
    device = generator.device if generator is not None else "cpu"
    return torch.randperm(num_critics, generator=generator, device=device)[:num_min_qs]


def td_target(
    rewards: Tensor,
    masks: Tensor,
    next_qs: Tensor,
    next_log_probs: Tensor,
    temperature: Tensor | float,
    discount: float,
    backup_entropy: bool,
    reward_floor: float | None = None,
    absorbing_margin: float = 1.0,
    target_entropy: float = 0.0,
) -> Tensor:
    """r + gamma * mask * (min_k Q'_k(s', a') - [alpha * log pi(a'|s')]); mask = 0 only on true terminals.

    `next_qs` (K, B) holds only the K sampled target members. With `reward_floor` (REBOOT's drops):
    non-terminal rewards are clipped up to the floor, and a terminal (mask 0) is an absorbing failure state
    that pays `reward_floor - absorbing_margin` per step for ever, plus, with the entropy backup, the entropy
    bonus alpha * target_entropy a policy at its target entropy earns per step. Its target is that per-step
    value over (1 - gamma), whatever the stored reward, so it sits below every way of carrying on, relabelled
    or not.
    """
    next_q = next_qs.min(dim=0).values
    if backup_entropy:
        next_q = next_q - temperature * next_log_probs
    if reward_floor is None:
        return rewards + discount * masks * next_q
    per_step = reward_floor - absorbing_margin
    if backup_entropy:
        per_step = per_step + temperature * target_entropy
    absorbing = torch.as_tensor(per_step / (1.0 - discount), dtype=rewards.dtype, device=rewards.device)
    carrying_on = rewards.clamp_min(reward_floor) + discount * next_q
    return torch.where(masks > 0, carrying_on, absorbing)


def critic_loss(qs: Tensor, target: Tensor) -> Tensor:
    """Mean squared TD error over ensemble members and batch: qs (E, B), target (B,)."""
    return (qs - target.unsqueeze(0)).pow(2).mean()


def actor_loss(qs: Tensor, log_probs: Tensor, temperature: Tensor | float) -> Tensor:
    """E[alpha * log pi(a|s) - mean_e Q_e(s, a)]: RLPD takes the ensemble mean, not the min."""
    return (temperature * log_probs - qs.mean(dim=0)).mean()


def temperature_loss(log_alpha: Tensor, log_probs: Tensor, target_entropy: float) -> Tensor:
    """alpha * (H - H_target) with H = -E[log pi]; minimising raises alpha when entropy is below target."""
    entropy = -log_probs.detach().mean()
    return log_alpha.exp() * (entropy - target_entropy)
