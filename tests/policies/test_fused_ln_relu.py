"""The fused LayerNorm + ReLU kernel computes what the composite ops compute: values and every gradient, float32 and
bfloat16, all members or a subset, with the critic frozen (the actor step), eager and compiled, and whole learner
updates; where it cannot be built the ensemble falls back to the composite ops."""

import shutil

import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy, fused_ln_relu
from lerobot_policy_rlpd.ensemble import CriticEnsemble

from reboot_lerobot.learner.rlpd import RLPDLearner

# With a compiler the kernel must build (a failed build fails these tests: ninja is a dependency); without one the
# fallback is what runs.
pytestmark = pytest.mark.skipif(shutil.which("c++") is None, reason="no C++ compiler to build the kernel")


def _pair(bf16: bool, hidden=(32, 48), members=10, in_features=7):
    torch.manual_seed(0)
    ref = CriticEnsemble(members, in_features, list(hidden), bf16_matmul=bf16)
    with torch.no_grad():  # non-trivial LayerNorm parameters, so a wrong scale or shift gradient shows
        for norm in ref.norms:
            norm.weight.uniform_(0.5, 1.5)
            norm.bias.normal_(0.0, 0.3)
        for linear in ref.linears:
            linear.bias.normal_(0.0, 0.3)
    fused = CriticEnsemble(members, in_features, list(hidden), bf16_matmul=bf16, fused_layernorm=True)
    fused.load_state_dict(ref.state_dict())
    assert fused.fused_layernorm and not ref.fused_layernorm
    return ref, fused


def _grads(ens, x, members, dq):
    ens.zero_grad()
    q = ens(x, members)
    q.backward(dq)
    return q.detach(), {n: p.grad.clone() for n, p in ens.named_parameters()}


@pytest.mark.parametrize("members", [None, [7, 2]])
def test_float32_values_and_gradients_match_the_composite_ops(members):
    ref, fused = _pair(bf16=False)
    x = torch.randn(33, 7)
    m = None if members is None else torch.tensor(members)
    dq = torch.randn(10 if m is None else 2, 33)
    q_ref, g_ref = _grads(ref, x, m, dq)
    q_fused, g_fused = _grads(fused, x, m, dq)
    torch.testing.assert_close(q_fused, q_ref, rtol=1e-5, atol=1e-5)
    for name in g_ref:
        torch.testing.assert_close(g_fused[name], g_ref[name], rtol=1e-4, atol=1e-5, msg=name)


@pytest.mark.parametrize("members", [None, [7, 2]])
def test_bfloat16_gradients_are_as_close_to_float32_as_the_composite_bf16_path(members):
    """bf16 operands round differently in the two paths, so compare both against the float32 truth."""
    truth, _ = _pair(bf16=False)
    ref, fused = _pair(bf16=True)
    m = None if members is None else torch.tensor(members)
    x, dq = torch.randn(64, 7), torch.randn(10 if m is None else 2, 64)
    q_t, g_t = _grads(truth, x, m, dq)
    q_r, g_r = _grads(ref, x, m, dq)
    q_f, g_f = _grads(fused, x, m, dq)
    assert (q_f - q_t).abs().max() <= 1.5 * (q_r - q_t).abs().max() + 1e-3
    for name in g_t:
        if not g_t[name].any():  # members not evaluated
            continue
        err_ref, err_fused = (g_r[name] - g_t[name]).norm(), (g_f[name] - g_t[name]).norm()
        assert err_fused <= 1.5 * err_ref + 1e-3 * g_t[name].norm(), name


def test_frozen_critic_passes_gradients_to_its_input_only():
    """The actor step freezes the critic: the kernel then skips the parameter sums but the input gradient holds."""
    ref, fused = _pair(bf16=False)
    for ens in (ref, fused):
        ens.requires_grad_(False)
    x = torch.randn(20, 7)
    grads = []
    for ens in (ref, fused):
        xi = x.clone().requires_grad_(True)
        ens(xi).mean().backward()
        grads.append(xi.grad)
        assert all(p.grad is None for p in ens.parameters())
    torch.testing.assert_close(grads[1], grads[0], rtol=1e-4, atol=1e-6)


def test_kernel_matches_its_reference_function_with_bf16_output():
    torch.manual_seed(1)
    x = torch.randn(3, 17, 40).to(torch.bfloat16)
    lb, w, b = torch.randn(3, 1, 40) * 0.2, torch.rand(3, 1, 40) + 0.5, torch.randn(3, 1, 40) * 0.2
    out = fused_ln_relu.ln_relu(x, lb, w, b, 1e-6, out_bf16=True)
    ref = fused_ln_relu.ln_relu_reference(x, lb, w, b, 1e-6, out_bf16=True)
    assert out.dtype == torch.bfloat16
    # the same float32 value rounds the same way, except where summation order moves it across a rounding edge
    assert (out.float() - ref.float()).abs().max() <= 2 ** -7 * ref.float().abs().max()


def test_a_nan_stays_nan_as_in_torch():
    """A diverging row must show up as NaN (the learner's loss check stops the run), not as a finite Q value."""
    ref, fused = _pair(bf16=False)
    x = torch.randn(4, 7)
    x[2, 3] = float("nan")
    q_ref, q_fused = ref(x), fused(x)
    assert torch.equal(torch.isnan(q_fused), torch.isnan(q_ref)) and torch.isnan(q_fused[:, 2]).all()
    torch.testing.assert_close(q_fused[:, [0, 1, 3]], q_ref[:, [0, 1, 3]], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_custom_ops_pass_torch_library_opcheck(dtype):
    """Schema, fake (meta) implementations and autograd registration, as torch.compile relies on them."""
    torch.manual_seed(2)
    x = torch.randn(3, 9, 16).to(dtype).requires_grad_(True)
    lb, w, b = (torch.randn(3, 1, 16).requires_grad_(True) for _ in range(3))
    wh, bh = torch.randn(3, 16, 1).requires_grad_(True), torch.randn(3, 1, 1).requires_grad_(True)
    torch.library.opcheck(fused_ln_relu._fwd, (x, lb, w, b, 1e-6, dtype == torch.bfloat16))
    torch.library.opcheck(fused_ln_relu._head_fwd, (x, lb, w, b, wh, bh, 1e-6))


def _cfg(**kw) -> RLPDConfig:
    return RLPDConfig(input_features={"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(5,))},
                      output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(3,))},
                      actor_hidden_dims=[16, 16], critic_hidden_dims=[16, 16], num_critics=10, batch_size=8,
                      utd_ratio=4, reward_floor=-2.0, **kw)


def _batch(n: int) -> dict:
    g = torch.Generator().manual_seed(1)
    return {"observations": {"observation.state": torch.randn(n, 5, generator=g)},
            "next_observations": {"observation.state": torch.randn(n, 5, generator=g)},
            "actions": torch.rand(n, 3, generator=g) * 2 - 1, "rewards": torch.randn(n, generator=g),
            "terminated": torch.arange(n) % 7 == 0, "truncated": torch.zeros(n, dtype=torch.bool),
            "relabel": torch.zeros(n, dtype=torch.bool)}


@pytest.mark.parametrize("compiled", [False, True])
def test_learner_updates_with_the_kernel_match_the_reference_updates(compiled):
    """Two whole updates (4 critic steps, actor, temperature), eager or compiled as one graph per step."""
    batch = _batch(32)
    learners = []
    for fused in (False, True):
        torch.manual_seed(0)
        learners.append(RLPDLearner(RLPDPolicy(_cfg(fused_layernorm=fused, compile=compiled and fused)), seed=0))
    infos = [[lr.update(batch) for _ in range(2)] for lr in learners]
    for a, b in zip(*infos):
        assert all(abs(a[k] - b[k]) <= 1e-4 * (1 + abs(a[k])) for k in a), (a, b)
    ref, fused = (lr.policy.state_dict() for lr in learners)
    for k in ref:
        torch.testing.assert_close(fused[k], ref[k], rtol=1e-4, atol=1e-5, msg=k)


def test_falls_back_to_the_composite_ops_where_the_kernel_cannot_build(monkeypatch):
    monkeypatch.setattr(fused_ln_relu, "available", lambda: False)
    ens = CriticEnsemble(4, 5, [8, 8], fused_layernorm=True)
    assert not ens.fused_layernorm
    assert ens(torch.randn(3, 5)).shape == (4, 3)


def test_a_lock_left_by_a_killed_build_is_cleared_and_a_live_one_kept(tmp_path, monkeypatch) -> None:
    """torch waits forever on a build lock whose build was killed; one older than any build is removed."""
    import os
    import time

    monkeypatch.setenv("TORCH_EXTENSIONS_DIR", str(tmp_path))
    stale, live = tmp_path / "stale_ext" / "lock", tmp_path / "live_ext" / "lock"
    for lock in (stale, live):
        lock.parent.mkdir()
        lock.touch()
    old = time.time() - 2 * fused_ln_relu.STALE_BUILD_LOCK_S
    os.utime(stale, (old, old))
    fused_ln_relu._clear_stale_build_lock("stale_ext")
    fused_ln_relu._clear_stale_build_lock("live_ext")
    assert not stale.exists() and live.exists()
