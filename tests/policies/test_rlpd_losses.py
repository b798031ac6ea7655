"""RLPD update semantics against hand-written references on fixed tensors: the 2-of-10 target without
replacement, TD target with and without entropy backup, critic/actor/temperature losses, tanh-Gaussian
log-probabilities, independent ensemble members (own LayerNorms, no gradient leaks), truncation vs
termination, the UTD schedule and the EMA targets."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy, losses
from lerobot_policy_rlpd.encoders import random_shift
from lerobot_policy_rlpd.ensemble import CriticEnsemble

from reboot_lerobot.learner.rlpd import RLPDLearner, relabel_rewards


def _cfg(**kw) -> RLPDConfig:
    base = dict(
        input_features={"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(5,))},
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(3,))},
        actor_hidden_dims=[16, 16], critic_hidden_dims=[16, 16], num_critics=10, batch_size=8, utd_ratio=4,
    )
    base.update(kw)
    return RLPDConfig(**base)


def test_target_members_without_replacement_fixed_generator():
    draws = [losses.sample_target_members(10, 2, torch.Generator().manual_seed(s)) for s in range(200)]
    assert all(d.shape == (2,) and d[0] != d[1] for d in draws)  # never the same member twice
    again = losses.sample_target_members(10, 2, torch.Generator().manual_seed(7))
    assert torch.equal(again, draws[7])  # reproducible from the generator
    pairs = {tuple(sorted(d.tolist())) for d in draws}
    assert len(pairs) > 30  # covers many of the 45 pairs
    counts = np.bincount(torch.cat(draws).numpy(), minlength=10)
    assert counts.min() > 15  # every member is drawn


def test_td_target_and_losses_match_reference():
    rewards = torch.tensor([1.0, -0.5, 0.0])
    masks = torch.tensor([1.0, 0.0, 1.0])  # the middle row ended in a true terminal
    next_qs = torch.tensor([[2.0, 5.0, -1.0], [3.0, 4.0, -2.0]])  # the 2 sampled members
    next_logp = torch.tensor([-1.0, 0.5, 2.0])
    alpha, gamma = 0.2, 0.99
    ref_plain = [1.0 + gamma * 2.0, -0.5, 0.0 + gamma * -2.0]
    ref_backup = [1.0 + gamma * (2.0 + 0.2), -0.5, 0.0 + gamma * (-2.0 - 0.4)]
    got = losses.td_target(rewards, masks, next_qs, next_logp, alpha, gamma, backup_entropy=False)
    assert torch.allclose(got, torch.tensor(ref_plain))
    got = losses.td_target(rewards, masks, next_qs, next_logp, alpha, gamma, backup_entropy=True)
    assert torch.allclose(got, torch.tensor(ref_backup))

    qs = torch.tensor([[1.0, 2.0, 3.0], [0.0, 2.0, 5.0]])
    target = torch.tensor([1.5, 2.0, 4.0])
    ref = sum((qs[e, b] - target[b]) ** 2 for e in range(2) for b in range(3)) / 6
    assert torch.isclose(losses.critic_loss(qs, target), torch.tensor(float(ref)))

    logp = torch.tensor([-1.0, 0.0, 1.0])
    ref_actor = sum(alpha * logp[b] - (qs[0, b] + qs[1, b]) / 2 for b in range(3)) / 3  # mean over members
    assert torch.isclose(losses.actor_loss(qs, logp, alpha), torch.tensor(float(ref_actor)))
    assert not torch.isclose(losses.actor_loss(qs, logp, alpha), (alpha * logp - qs.min(0).values).mean())

    log_alpha = torch.tensor(math.log(0.5), requires_grad=True)
    t_loss = losses.temperature_loss(log_alpha, logp, target_entropy=-1.5)
    assert torch.isclose(t_loss, torch.tensor(0.5 * (0.0 - -1.5)))  # entropy = -mean(logp) = 0
    t_loss.backward()
    assert log_alpha.grad > 0  # entropy above target -> lower the temperature


def test_tanh_gaussian_log_prob_matches_torch_distributions():
    torch.manual_seed(0)
    policy = RLPDPolicy(_cfg())
    z = torch.randn(64, 5)
    actions, logp = policy.actor.sample(z, torch.Generator().manual_seed(0))
    keep = actions.abs().amax(-1) < 0.999  # atanh of saturated float32 samples is not invertible
    assert keep.sum() > 40
    z, actions, logp = z[keep], actions[keep], logp[keep]
    mean, log_std = policy.actor(z)
    base = torch.distributions.Normal(mean, log_std.exp())
    dist = torch.distributions.TransformedDistribution(
        base, [torch.distributions.TanhTransform(cache_size=1)]
    )
    u = torch.atanh(actions.clamp(-1 + 1e-6, 1 - 1e-6))
    ref = base.log_prob(u).sum(-1) - torch.log1p(-actions.pow(2) + 1e-12).sum(-1)
    assert torch.allclose(logp, ref, atol=1e-3)
    assert torch.allclose(dist.log_prob(actions).sum(-1), ref, atol=1e-2)
    assert torch.equal(policy.actor.mode(z), torch.tanh(mean))
    assert log_std.min() >= -20 and log_std.max() <= 2


def test_ensemble_members_are_independent():
    torch.manual_seed(0)
    ens = CriticEnsemble(10, 7, [32, 32], layer_norm=True)
    x = torch.randn(9, 7)
    before = ens(x).detach()
    with torch.no_grad():  # perturb member 3's own LayerNorm only
        ens.norms[0].weight[3] += 0.5
        ens.norms[1].bias[3] -= 0.3
    after = ens(x).detach()
    changed = (after - before).abs().amax(dim=1) > 1e-6
    assert changed.tolist() == [i == 3 for i in range(10)]

    ens.zero_grad()
    ens(x)[5].sum().backward()  # the loss of member 5 alone
    for p in ens.parameters():
        g = p.grad.reshape(10, -1).abs().sum(dim=1)
        assert g[5] > 0 and torch.count_nonzero(g) == 1  # gradients do not leak into other members

    members = torch.tensor([7, 2])
    assert torch.allclose(ens(x, members), ens(x)[members], atol=1e-6)  # subset = those members' outputs
    per_member = torch.stack([ens(x, torch.tensor([e]))[0] for e in range(10)])
    assert torch.allclose(per_member, ens(x), atol=1e-6)


def test_ensemble_members_are_separately_initialised_and_bf16_close():
    torch.manual_seed(0)
    ens = CriticEnsemble(10, 7, [32, 32])
    w = ens.linears[0].weight
    assert not torch.allclose(w[0], w[1])
    x = torch.randn(9, 7)
    ens_bf16 = CriticEnsemble(10, 7, [32, 32], bf16_matmul=True)
    ens_bf16.load_state_dict(ens.state_dict())
    assert ens_bf16(x).dtype == torch.float32
    assert torch.allclose(ens_bf16(x), ens(x), atol=0.05, rtol=0.02)


def _batch(n: int, terminated: list[bool], truncated: list[bool]) -> dict:
    g = torch.Generator().manual_seed(1)
    return {
        "observations": {"observation.state": torch.randn(n, 5, generator=g)},
        "next_observations": {"observation.state": torch.randn(n, 5, generator=g)},
        "actions": torch.rand(n, 3, generator=g) * 2 - 1,
        "rewards": torch.randn(n, generator=g),
        "terminated": torch.tensor(terminated),
        "truncated": torch.tensor(truncated),
        "relabel": torch.zeros(n, dtype=torch.bool),
    }


def test_truncation_is_not_termination():
    learner = RLPDLearner(RLPDPolicy(_cfg(utd_ratio=1, batch_size=4)), seed=0)
    batch = _batch(4, terminated=[False, True, False, False], truncated=[False, False, True, False])
    data = learner.prepare(batch)
    assert data["masks"].tolist() == [1.0, 0.0, 1.0, 1.0]  # only the true terminal stops bootstrapping


def test_critic_step_matches_manual_reference():
    policy = RLPDPolicy(_cfg(utd_ratio=1, backup_entropy=True))
    batch = _batch(8, [False] * 7 + [True], [False] * 8)
    learner = RLPDLearner(policy, seed=0)
    data = learner.prepare(batch)
    gen_state = learner.generator.get_state()
    noise = policy.draw_critic_noise(8, learner.generator)
    loss, _ = policy.critic_loss_given_noise(data["observations"], data["actions"], data["rewards"],
                                             data["masks"], data["next_observations"], *noise)
    # Reference, by hand, with the same random stream: next action sample, then the member draw.
    g = torch.Generator()
    g.set_state(gen_state)
    with torch.no_grad():
        nz = data["next_observations"]["observation.state"]
        mean, log_std = policy.actor(nz)
        eps = torch.randn(mean.shape, generator=g)
        u = mean + log_std.exp() * eps
        logp = (torch.distributions.Normal(mean, log_std.exp()).log_prob(u)
                - 2 * (math.log(2) - u - torch.nn.functional.softplus(-2 * u))).sum(-1)
        members = torch.randperm(10, generator=g)[:2]
        target_q = torch.stack(
            [
                policy.critic_target(torch.cat([nz, torch.tanh(u)], -1), torch.tensor([int(m)]))[0]
                for m in members
            ]
        )
        y = data["rewards"] + 0.99 * data["masks"] * (target_q.min(0).values - policy.temperature * logp)
    q = policy.critic(torch.cat([data["observations"]["observation.state"], data["actions"]], -1))
    assert torch.isclose(loss, ((q - y) ** 2).mean(), atol=1e-5)


def test_update_runs_utd_critic_steps_then_actor_and_ema():
    policy = RLPDPolicy(_cfg(utd_ratio=4, batch_size=8, tau=0.005))
    learner = RLPDLearner(policy, seed=0)
    calls = []
    orig_critic, orig_actor = learner.critic_step, learner.actor_step
    learner.critic_step = lambda mb: calls.append(("critic", mb["rewards"].shape[0])) or orig_critic(mb)
    learner.actor_step = lambda mb: calls.append(("actor", mb["rewards"].shape[0])) or orig_actor(mb)
    target_before = policy.critic_target.linears[0].weight.detach().clone()
    online_before = policy.critic.linears[0].weight.detach().clone()
    info = learner.update(_batch(32, [False] * 32, [False] * 32))
    assert calls == [("critic", 8)] * 4 + [("actor", 8)]
    assert {"critic_loss", "actor_loss", "temperature_loss", "temperature", "entropy"} <= set(info)
    # after one critic step the target moved by tau towards the online weights
    assert not torch.equal(policy.critic_target.linears[0].weight, target_before)
    step = (policy.critic_target.linears[0].weight - target_before).abs().max()
    assert step < 0.05 * (policy.critic.linears[0].weight - online_before).abs().max() + 1e-3
    with pytest.raises(ValueError, match="utd_ratio=4"):
        learner.update(_batch(30, [False] * 30, [False] * 30))


@pytest.mark.parametrize("tau", [0.005, 0.25])
def test_target_update_is_polyak_with_exactly_tau(tau):
    policy = RLPDPolicy(_cfg(utd_ratio=1, tau=tau))
    learner = RLPDLearner(policy, seed=0)
    before = [p.detach().clone() for p in policy.critic_target.parameters()]
    learner.critic_step(learner.prepare(_batch(8, [False] * 8, [False] * 8)))
    for b, online, target in zip(before, policy.critic.parameters(), policy.critic_target.parameters()):
        torch.testing.assert_close(target, (1 - tau) * b + tau * online.detach(), rtol=0, atol=1e-7)


def test_actor_step_leaves_critic_and_encoder_untouched():
    policy = RLPDPolicy(_cfg())
    learner = RLPDLearner(policy, seed=0)
    data = learner.prepare(_batch(8, [False] * 8, [False] * 8))
    critic_before = [p.detach().clone() for p in policy.critic.parameters()]
    learner.actor_step(data)
    assert all(torch.equal(a, b) for a, b in zip(critic_before, policy.critic.parameters()))
    assert all(p.grad is None for p in policy.critic.parameters())


def test_relabel_only_flagged_rows():
    batch = _batch(4, [False] * 4, [False] * 4)
    batch["relabel"] = torch.tensor([True, False, True, False])
    seen = {}

    def reward_fn(obs):
        seen["n"] = len(obs["observation.state"])
        return np.full(len(obs["observation.state"]), 7.0)

    out = relabel_rewards(batch, reward_fn)
    assert seen["n"] == 2
    assert out["rewards"][[0, 2]].tolist() == [7.0, 7.0]
    assert torch.equal(out["rewards"][[1, 3]], batch["rewards"][[1, 3]])  # frozen rewards kept


def test_random_shift_edge_padding_and_independence():
    img = torch.arange(2 * 3 * 8 * 8, dtype=torch.float32).reshape(2, 3, 8, 8)
    out = random_shift(img.to(torch.uint8), pad=4, generator=torch.Generator().manual_seed(0))
    assert out.dtype == torch.uint8 and out.shape == (2, 3, 8, 8)
    shifted = random_shift(img, pad=4, generator=torch.Generator().manual_seed(3))
    # every output pixel is some input pixel of the same image and channel (edge replicate, no zeros added)
    for b in range(2):
        for c in range(3):
            assert set(shifted[b, c].flatten().tolist()) <= set(img[b, c].flatten().tolist())
    assert torch.equal(random_shift(img, pad=0), img)
    many = random_shift(img.repeat(16, 1, 1, 1), pad=4, generator=torch.Generator().manual_seed(1))
    assert len({tuple(m[0, 0, :2].tolist()) for m in many}) > 3  # per-image shifts differ


def test_one_backward_for_actor_and_temperature_gives_their_separate_gradients():
    """The actor loss reads alpha detached and the temperature loss reads log-probs detached, so the summed
    backward of `RLPDLearner.actor_step` leaves each parameter exactly the gradient of its own loss."""
    policy = RLPDPolicy(_cfg())
    obs = {"observation.state": torch.randn(8, 5, generator=torch.Generator().manual_seed(0))}
    eps = policy.draw_actor_noise(8, torch.Generator().manual_seed(1))
    params = [*policy.actor.parameters(), policy.log_alpha]
    policy.critic.requires_grad_(False)
    separate = []
    for pick in (0, 1):
        losses_ = policy.actor_losses_given_noise(obs, eps)
        separate.append(torch.autograd.grad(losses_[pick], params, allow_unused=True))
    a_loss, t_loss, _ = policy.actor_losses_given_noise(obs, eps)
    summed = torch.autograd.grad(a_loss + t_loss, params)
    for g, ga, gt in zip(summed, *separate):
        assert (ga is None) != (gt is None)  # each parameter belongs to exactly one of the two losses
        assert torch.equal(g, ga if ga is not None else gt)


def test_compiled_update_matches_eager():
    """compile=True compiles each step's losses whole; same draws, same schedule, float32 results within
    rounding."""
    batch = _batch(32, [False] * 31 + [True], [False] * 32)
    learners = []
    for compiled in (False, True):
        torch.manual_seed(0)
        learners.append(RLPDLearner(RLPDPolicy(_cfg(compile=compiled, reward_floor=-2.0)), seed=0))
    infos = [[lr.update(batch) for _ in range(2)] for lr in learners]
    for a, b in zip(*infos):
        assert a.keys() == b.keys() and all(abs(a[k] - b[k]) <= 1e-4 * (1 + abs(a[k])) for k in a)
    eager, compiled = (lr.policy.state_dict() for lr in learners)
    for k in eager:
        torch.testing.assert_close(compiled[k], eager[k], rtol=1e-4, atol=1e-5, msg=k)
    assert torch.equal(learners[0].generator.get_state(), learners[1].generator.get_state())


def test_compiled_steps_are_whole_graphs_compiled_once():
    """fullgraph=True: each step is one graph (a break raises instead of silently running eagerly), and later
    updates on other data and other minibatch slices reuse the first update's graphs without recompiling."""
    import torch._dynamo
    from torch._dynamo.utils import counters

    torch._dynamo.reset()
    counters.clear()
    learner = RLPDLearner(RLPDPolicy(_cfg(compile=True, reward_floor=-2.0)), seed=0)
    batch = _batch(32, [False] * 31 + [True], [False] * 30 + [True, False])
    learner.update(batch)
    graphs = counters["stats"]["unique_graphs"]
    assert graphs == 2, dict(counters["stats"])  # the critic step and the actor step
    assert not counters["graph_break"], dict(counters["graph_break"])
    with torch._dynamo.config.patch(error_on_recompile=True):  # a recompile raises
        for k in range(3):
            g = torch.Generator().manual_seed(10 + k)
            other = {**batch, "rewards": torch.randn(32, generator=g),
                     "terminated": torch.rand(32, generator=g) < 0.2,
                     "observations": {"observation.state": torch.randn(32, 5, generator=g)}}
            info = learner.update(other)
            assert np.isfinite(list(info.values())).all()
    assert counters["stats"]["unique_graphs"] == graphs
    assert not counters["recompiles"] and not counters["graph_break"]


def test_sample_keeps_the_leading_shape_of_the_features():
    """Noise is (*z.shape[:-1], A): a single unbatched (D,) input gives an (A,) action and a scalar
    log-prob."""
    policy = RLPDPolicy(_cfg())
    actor = policy.actor
    z = torch.randn(4, 5, generator=torch.Generator().manual_seed(0))
    one, logp_one = actor.sample(z[0], torch.Generator().manual_seed(1))
    assert one.shape == (3,) and logp_one.shape == ()
    batched, logp = actor.sample(z, torch.Generator().manual_seed(1))
    assert batched.shape == (4, 3) and logp.shape == (4,)
    torch.testing.assert_close(one, batched[0])  # same first draw, same action
    torch.testing.assert_close(logp_one, logp[0])
    grid, logp_grid = actor.sample(z.reshape(2, 2, 5), torch.Generator().manual_seed(1))
    assert grid.shape == (2, 2, 3) and logp_grid.shape == (2, 2)
    torch.testing.assert_close(grid.reshape(4, 3), batched)
    # an int batch size draws what it always drew
    assert torch.equal(actor.draw_noise(4, torch.Generator().manual_seed(2)),
                       torch.randn(4, 3, generator=torch.Generator().manual_seed(2)))
    assert actor.draw_noise((), torch.Generator().manual_seed(2)).shape == (3,)
    action = policy.sample_action({"observation.state": z[0]}, torch.Generator().manual_seed(1))
    assert action.shape == (3,) and bool((action.abs() <= 1).all())
