"""The learner's UTD-4 update against a hand-written reference, step by step.

The reference below re-implements one RLPD update (ikostrikov/rlpd `sac_learner.py`) in plain eager torch on
its own copies of the weights, with its own Adam and its own Polyak update, and consumes the learner's random
stream in the learner's order: per critic step the next-action noise, then the 2-of-10 target members; after
the UTD critic steps, the actor's noise. For every critic step it recomputes

    y = r + gamma * mask * (min_{k in 2 members} Q'_k(s', a') - [alpha * log pi(a'|s')]),   a' ~ pi(s'),

(with `reward_floor`: r clipped up to the floor, and a terminal worth (floor - margin [+ alpha * H_target]) /
(1 - gamma)), the mean squared TD error over all 10 members, the Adam step and the EMA of the target critic;
then, on the last minibatch, the actor loss (alpha detached, mean over all 10 critics' Q, the critic not
updated) and the temperature loss (log-probabilities detached). The network forward passes use the same tensor
operations as the modules (so the eager learner must agree bit for bit); the ensemble's per-member semantics
are checked on their own in test_rlpd_losses.py. The compiled learner must agree within rtol 1e-4.
"""

from __future__ import annotations

import math

import pytest
import torch
import torch._dynamo
import torch.nn.functional as F
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy
from torch._dynamo.utils import counters

from reboot_lerobot.learner.rlpd import RLPDLearner

STATE = "observation.state"
S_DIM, A_DIM, B, UTD, E = 5, 3, 8, 4, 10
BETAS, ADAM_EPS = (0.9, 0.999), 1e-8  # torch.optim.Adam's defaults, as RLPD's optax.adam


def _cfg(**kw) -> RLPDConfig:
    base = dict(
        input_features={STATE: PolicyFeature(type=FeatureType.STATE, shape=(S_DIM,))},
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(A_DIM,))},
        action_low=[-2.0, 0.0, -1.0], action_high=[2.0, 1.0, 1.0],
        actor_hidden_dims=[16, 16], critic_hidden_dims=[16, 16], num_critics=E, num_min_qs=2,
        batch_size=B, utd_ratio=UTD, tau=0.05,  # a large tau so that the target moves visibly
        actor_lr=1e-3, critic_lr=1e-3, temperature_lr=1e-3,
    )
    base.update(kw)
    return RLPDConfig(**base)


def _batch(seed: int) -> dict:
    n = B * UTD
    g = torch.Generator().manual_seed(seed)
    low, high = torch.tensor([-2.0, 0.0, -1.0]), torch.tensor([2.0, 1.0, 1.0])
    terminated = torch.zeros(n, dtype=torch.bool)
    terminated[[3, 12, 13, 30]] = True  # terminals in three of the four minibatches
    truncated = torch.zeros(n, dtype=torch.bool)
    truncated[[5, 20]] = True  # a time limit still bootstraps
    return {
        "observations": {STATE: torch.randn(n, S_DIM, generator=g)},
        "next_observations": {STATE: torch.randn(n, S_DIM, generator=g)},
        # a few outside the bounds
        "actions": low + (high - low) * torch.rand(n, A_DIM, generator=g) * 1.1 - 0.05,
        "rewards": 2.0 * torch.randn(n, generator=g) - 1.0,  # some below reward_floor=-2
        "terminated": terminated,
        "truncated": truncated,
        "relabel": torch.zeros(n, dtype=torch.bool),
        "is_prior": torch.arange(n) % 2 == 0,  # half prior, half online in every minibatch
    }


# ---- the reference -----------------------------------------------------------------------------------------
class Adam:
    """torch.optim.Adam's update by hand (no weight decay, no amsgrad).

    `fused=True` (the learner's actor and critic optimisers) also runs torch's fused CPU kernel on the same
    state, checks that it is this update up to float32 rounding (its vector and scalar paths contract
    multiply-adds differently from separate tensor ops, a last-bit difference), and keeps the kernel's result,
    so that the rest of the reference can be compared with the learner bit for bit."""

    def __init__(self, params: list[torch.Tensor], lr: float, fused: bool = False):
        self.params, self.lr, self.t, self.fused = params, lr, 0, fused
        self.m = [torch.zeros_like(p) for p in params]
        self.v = [torch.zeros_like(p) for p in params]

    @torch.no_grad()
    def step(self, grads: list[torch.Tensor]) -> None:
        self.t += 1
        b1, b2 = BETAS
        step_size = self.lr / (1.0 - b1 ** self.t)
        bc2_sqrt = math.sqrt(1.0 - b2 ** self.t)
        by_hand = []
        for p, g, m, v in zip(self.params, grads, self.m, self.v):
            m, v = m.lerp(g, 1.0 - b1), v.mul(b2).addcmul_(g, g, value=1.0 - b2)  # b m + (1 - b) g, ... g^2
            # lr m^ / (v^ + eps)
            by_hand.append((p.addcdiv(m, v.sqrt() / bc2_sqrt + ADAM_EPS, value=-step_size), m, v))
        if self.fused:
            steps = [torch.tensor(float(self.t)) for _ in self.params]
            torch._fused_adam_(
                self.params,
                list(grads),
                self.m,
                self.v,
                [],
                steps,
                lr=self.lr,
                beta1=b1,
                beta2=b2,
                weight_decay=0.0,
                eps=ADAM_EPS,
                amsgrad=False,
                maximize=False,
            )
            for (p_, m_, v_), p, m, v in zip(by_hand, self.params, self.m, self.v):
                torch.testing.assert_close(m, m_, rtol=0, atol=0)
                torch.testing.assert_close(v, v_, rtol=1e-6, atol=0)
                torch.testing.assert_close(p, p_, rtol=1e-6, atol=1e-9)
            return
        for (p_, m_, v_), p, m, v in zip(by_hand, self.params, self.m, self.v):
            p.copy_(p_), m.copy_(m_), v.copy_(v_)


class Reference:
    """One RLPD agent on plain tensors, started from a copy of `policy`'s weights and `generator`'s state."""

    def __init__(self, policy: RLPDPolicy, generator: torch.Generator):
        cfg = policy.config
        self.cfg = cfg
        self.p = {k: v.detach().clone() for k, v in policy.named_parameters()}
        self.p.update({k: v.detach().clone() for k, v in policy.named_buffers()})
        self.p.update(
            {f"critic_target.{k}": v.detach().clone() for k, v in policy.critic_target.named_parameters()}
        )
        self.actor_keys = sorted(k for k in self.p if k.startswith("actor."))
        self.critic_keys = sorted(k for k in self.p if k.startswith("critic."))
        assert not any(k.startswith("encoder.") for k in self.p)  # state-only: the encoder has no weights
        self.optim = {
            "critic": Adam([self.p[k] for k in self.critic_keys], cfg.critic_lr, fused=True),
            "actor": Adam([self.p[k] for k in self.actor_keys], cfg.actor_lr, fused=True),
            "temperature": Adam([self.p["log_alpha"]], cfg.temperature_lr),
        }
        self.gen = torch.Generator()
        self.gen.set_state(generator.get_state())
        self.target_entropy = -A_DIM / 2.0

    # networks
    def pi(self, s: torch.Tensor, eps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """a = tanh(mean + std * eps), log pi(a|s) = log N(u; mean, std) - sum log(1 - tanh(u)^2)."""
        p, h, i = self.p, s, 0
        while f"actor.trunk.{i}.weight" in p:
            h = F.relu(F.linear(h, p[f"actor.trunk.{i}.weight"], p[f"actor.trunk.{i}.bias"]))
            i += 2
        mean = F.linear(h, p["actor.mean.weight"], p["actor.mean.bias"])
        log_std = F.linear(h, p["actor.log_std.weight"], p["actor.log_std.bias"]).clamp(-20.0, 2.0)
        u = mean + log_std.exp() * eps
        log_n = (-0.5 * eps.pow(2) - log_std - 0.5 * math.log(2.0 * math.pi)).sum(-1)
        log_det = (2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(-1)  # log(1 - tanh(u)^2), stably
        return torch.tanh(u), log_n - log_det

    def q(
        self, prefix: str, s: torch.Tensor, a: torch.Tensor, members: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(members, B) Q-values: per member Dense -> its own LayerNorm -> ReLU, twice, then Dense(1)."""
        p = self.p

        def w(name: str) -> torch.Tensor:
            t = p[f"{prefix}.{name}"]
            return t if members is None else t[members]

        h = torch.cat([s, a], dim=-1)
        for i in range(len(self.cfg.critic_hidden_dims)):
            weight = w(f"linears.{i}.weight")
            x = h.expand(weight.shape[0], *h.shape) if h.dim() == 2 else h
            h = torch.baddbmm(w(f"linears.{i}.bias"), x, weight)
            h = F.relu(
                torch.addcmul(
                    w(f"norms.{i}.bias"), F.layer_norm(h, h.shape[-1:], eps=1e-6), w(f"norms.{i}.weight")
                )
            )
        return ((h * w("head.weight").transpose(1, 2)).sum(-1, keepdim=True) + w("head.bias")).squeeze(-1)

    def unit(self, actions: torch.Tensor) -> torch.Tensor:
        low, high = self.p["action_low"], self.p["action_high"]
        return (2.0 * (actions - low) / (high - low) - 1.0).clamp(-1.0, 1.0)

    # steps
    def target(self, r: torch.Tensor, done: torch.Tensor, s2: torch.Tensor, eps: torch.Tensor,
               members: torch.Tensor) -> torch.Tensor:
        cfg = self.cfg
        alpha = self.p["log_alpha"].exp()
        a2, logp2 = self.pi(s2, eps)
        next_q = self.q("critic_target", s2, a2, members).min(dim=0).values
        if cfg.backup_entropy:
            next_q = next_q - alpha * logp2
        mask = 1.0 - done.float()
        if cfg.reward_floor is None:
            return r + cfg.discount * mask * next_q
        drop_value = cfg.reward_floor - cfg.absorbing_margin
        if cfg.backup_entropy:
            drop_value = drop_value + alpha * self.target_entropy
        absorbing = torch.as_tensor(drop_value / (1.0 - cfg.discount), dtype=torch.float32)
        return torch.where(done, absorbing, r.clamp_min(cfg.reward_floor) + cfg.discount * next_q)

    def critic_step(self, mb: dict) -> dict[str, torch.Tensor]:
        s, s2 = mb["observations"][STATE], mb["next_observations"][STATE]
        eps = torch.randn((s.shape[0], A_DIM), generator=self.gen)  # 1. the next-action noise
        members = torch.randperm(E, generator=self.gen)[: self.cfg.num_min_qs]  # 2. the target members
        assert members.unique().numel() == self.cfg.num_min_qs
        with torch.no_grad():
            y = self.target(mb["rewards"].float(), mb["terminated"], s2, eps, members)
        params = [self.p[k].requires_grad_(True) for k in self.critic_keys]
        qs = self.q("critic", s, self.unit(mb["actions"].float()))
        loss = (qs - y.unsqueeze(0)).pow(2).mean()  # over all members and rows
        grads = torch.autograd.grad(loss, params)
        for t in params:
            t.requires_grad_(False)
        self.optim["critic"].step(list(grads))
        with torch.no_grad():  # Polyak: target <- (1 - tau) target + tau online, after every critic step
            for k in self.critic_keys:
                self.p[f"critic_target.{k.removeprefix('critic.')}"].lerp_(self.p[k], self.cfg.tau)
        return {"critic_loss": loss.detach(), "q_mean": qs.detach().mean()}

    def actor_step(self, mb: dict) -> dict[str, torch.Tensor]:
        s = mb["observations"][STATE]
        eps = torch.randn((s.shape[0], A_DIM), generator=self.gen)  # 3. the actor's noise
        actor = [self.p[k].requires_grad_(True) for k in self.actor_keys]
        log_alpha = self.p["log_alpha"].requires_grad_(True)
        a, logp = self.pi(s, eps)
        alpha = log_alpha.exp().detach()
        actor_loss = (alpha * logp - self.q("critic", s, a).mean(dim=0)).mean()  # mean over ALL critics
        entropy = -logp.detach().mean()
        temperature_loss = log_alpha.exp() * (entropy - self.target_entropy)
        g_actor = torch.autograd.grad(actor_loss, actor)
        (g_alpha,) = torch.autograd.grad(temperature_loss, [log_alpha])
        for t in [*actor, log_alpha]:
            t.requires_grad_(False)
        self.optim["actor"].step(list(g_actor))
        self.optim["temperature"].step([g_alpha])
        return {"actor_loss": actor_loss.detach(), "temperature_loss": temperature_loss.detach(),
                "entropy": entropy, "temperature": alpha}

    def update(self, batch: dict, on_critic_step) -> dict[str, float]:
        stats = {}
        for i in range(UTD):
            mb = {k: ({kk: vv[i * B:(i + 1) * B] for kk, vv in v.items()} if isinstance(v, dict)
                      else v[i * B:(i + 1) * B]) for k, v in batch.items()}
            stats.update(self.critic_step(mb))
            on_critic_step(self.weights())
        stats.update(self.actor_step(mb))  # the last minibatch
        return {k: float(v) for k, v in stats.items()}

    def weights(self) -> dict[str, torch.Tensor]:
        return {k: v.detach().clone() for k, v in self.p.items() if k not in ("action_low", "action_high")}


def _learner_weights(policy: RLPDPolicy) -> dict[str, torch.Tensor]:
    out = {k: v.detach().clone() for k, v in policy.named_parameters()}
    out.update({f"critic_target.{k}": v.detach().clone() for k, v in policy.critic_target.named_parameters()})
    return out


def _assert_same(
    got: dict[str, torch.Tensor], want: dict[str, torch.Tensor], exact: bool, where: str
) -> None:
    assert got.keys() == want.keys(), where
    for k in want:
        if exact:
            assert torch.equal(got[k], want[k]), (
                f"{where}: {k} differs by {(got[k] - want[k]).abs().max():.3g}"
            )
        else:
            torch.testing.assert_close(
                got[k], want[k], rtol=1e-4, atol=1e-5, msg=lambda m, k=k: f"{where}: {k}: {m}"
            )


@pytest.mark.parametrize("compiled", [False, True], ids=["eager", "compiled"])
@pytest.mark.parametrize("backup_entropy", [True, False], ids=["backup", "no_backup"])
@pytest.mark.parametrize("reward_floor", [None, -2.0], ids=["no_floor", "floor"])
def test_update_matches_hand_written_reference(reward_floor, backup_entropy, compiled):
    if compiled:  # fresh compile caches: the graphs below are this learner's own, and counted
        torch._dynamo.reset()
        counters.clear()
    torch.manual_seed(0)
    cfg = _cfg(reward_floor=reward_floor, backup_entropy=backup_entropy, compile=compiled)
    policy = RLPDPolicy(cfg)
    with torch.no_grad():  # start away from the zero biases and unit LayerNorms, and off alpha = 1
        for p in [*policy.critic.parameters(), *policy.actor.parameters()]:
            p.add_(0.1 * torch.randn(p.shape))
        policy.critic_target.load_state_dict(policy.critic.state_dict())
        for p in policy.critic_target.parameters():
            p.add_(0.05 * torch.randn(p.shape))  # the target is not the online critic
        policy.log_alpha.fill_(math.log(0.3))
    learner = RLPDLearner(policy, seed=0)
    ref = Reference(policy, learner.generator)
    exact = not compiled

    learner_steps: list[dict[str, torch.Tensor]] = []
    critic_step = learner.critic_step

    def recording_critic_step(mb):
        info = critic_step(mb)
        learner_steps.append(_learner_weights(policy))
        return info

    learner.critic_step = recording_critic_step
    start = ref.weights()
    for n, seed in enumerate((1, 2), start=1):
        batch = _batch(seed)
        ref_steps: list[dict[str, torch.Tensor]] = []
        want = ref.update(batch, ref_steps.append)
        learner_steps.clear()
        got = learner.update(batch)
        assert len(learner_steps) == UTD
        for i, (g, w) in enumerate(zip(learner_steps, ref_steps)):
            _assert_same(g, w, exact, f"update {n}, critic step {i + 1}")
        _assert_same(_learner_weights(policy), ref.weights(), exact, f"update {n}, after the actor step")
        assert got.keys() == want.keys()
        for k in want:
            if exact:
                assert got[k] == want[k], (n, k, got[k], want[k])
            else:
                assert got[k] == pytest.approx(want[k], rel=1e-4, abs=1e-5), (n, k)
        assert torch.equal(learner.generator.get_state(), ref.gen.get_state()), f"update {n}: random stream"
    if compiled:  # the compiled steps really ran compiled: one whole graph each, no fallback, no recompile
        assert counters["stats"]["unique_graphs"] == 2 and not counters["graph_break"], dict(
            counters["stats"]
        )
    # not vacuous: every weight of the critic, its target and the actor moved, and so did alpha
    moved = {k: not torch.equal(start[k], v) for k, v in ref.weights().items()}
    assert moved["log_alpha"] and all(v for k, v in moved.items() if k.endswith("weight")), moved


def test_reference_terminal_rule_by_hand():
    """The reference's target on a hand-made row pair, so that it is not merely the learner's formula
    again."""
    policy = RLPDPolicy(_cfg(reward_floor=-2.0, backup_entropy=True))
    ref = Reference(policy, torch.Generator().manual_seed(0))
    with torch.no_grad():
        ref.p["log_alpha"].fill_(math.log(0.5))
    s2 = torch.zeros(2, S_DIM)
    eps = torch.zeros(2, A_DIM)
    members = torch.tensor([1, 4])
    y = ref.target(torch.tensor([-5.0, -5.0]), torch.tensor([False, True]), s2, eps, members)
    a2, logp2 = ref.pi(s2, eps)
    q_min = ref.q("critic_target", s2, a2, members).min(0).values
    assert y[0] == pytest.approx(float(-2.0 + 0.99 * (q_min[0] - 0.5 * logp2[0])), rel=1e-6)  # reward floored
    assert y[1] == pytest.approx((-2.0 - 1.0 + 0.5 * -1.5) / (1 - 0.99), rel=1e-6)  # absorbing drop
