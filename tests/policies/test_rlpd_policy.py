"""The `rlpd` LeRobot policy plugin: discovery through LeRobot's factory, save/load round trip with identical
actions, action scaling to the bounds, pixel observations through both encoders, MobileNetV3 weights from a
local file, the model card, and a clear offline error from push_to_hub."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy, make_rlpd_pre_post_processors

from reboot_lerobot.learner.rlpd import RLPDLearner

STATE = "observation.state"
CAM = "observation.images.overhead"


def _cfg(images: bool = False, **kw) -> RLPDConfig:
    feats = {STATE: PolicyFeature(type=FeatureType.STATE, shape=(6,)),
             "observation.environment_state": PolicyFeature(type=FeatureType.ENV, shape=(3,))}
    if images:
        feats[CAM] = PolicyFeature(type=FeatureType.VISUAL, shape=(3, 32, 32))
        feats["observation.images.palm"] = PolicyFeature(type=FeatureType.VISUAL, shape=(3, 32, 32))
    base = dict(
        input_features=feats,
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(4,))},
        action_low=[-2.0, 0.0, 0.0, -0.5],
        action_high=[2.0, 1.0, 3.0, 0.5],
        actor_hidden_dims=[32, 32],
        critic_hidden_dims=[32, 32],
        batch_size=8,
        utd_ratio=2,
    )
    base.update(kw)
    return RLPDConfig(**base)


def _obs(n: int, images: bool, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    obs = {
        STATE: torch.randn(n, 6, generator=g),
        "observation.environment_state": torch.randn(n, 3, generator=g),
    }
    if images:
        for k in (CAM, "observation.images.palm"):
            obs[k] = torch.randint(0, 256, (n, 3, 32, 32), dtype=torch.uint8, generator=g)
    return obs


def _batch(n: int, images: bool) -> dict:
    return {
        "observations": _obs(n, images, 1),
        "next_observations": _obs(n, images, 2),
        "actions": torch.rand(n, 4),
        "rewards": torch.randn(n),
        "terminated": torch.zeros(n, dtype=torch.bool),
        "truncated": torch.zeros(n, dtype=torch.bool),
        "relabel": torch.zeros(n, dtype=torch.bool),
    }


def test_plugin_resolves_through_lerobot_factory():
    from lerobot.policies.factory import get_policy_class, make_policy_config

    assert get_policy_class("rlpd") is RLPDPolicy
    cfg = make_policy_config(
        "rlpd", input_features=_cfg().input_features, output_features=_cfg().output_features
    )
    assert isinstance(cfg, RLPDConfig) and cfg.type == "rlpd"
    pre, post = make_rlpd_pre_post_processors(cfg)
    out = pre({STATE: torch.randn(6), "observation.environment_state": torch.randn(3)})
    assert out[STATE].shape == (1, 6)  # batched, not normalised
    assert cfg.resolved_target_entropy == -2.0 and cfg.resolved_init_temperature == 1.0
    assert _cfg(images=True).resolved_init_temperature == 0.1


@pytest.mark.parametrize("images", [False, True])
def test_save_load_round_trip_identical_actions(tmp_path, images):
    policy = RLPDPolicy(_cfg(images=images))
    RLPDLearner(policy, seed=0).update(_batch(16, images))  # trained weights, not the initial ones
    policy.eval()
    obs = _obs(5, images, seed=3)
    actions = policy.select_action(obs)
    policy.save_pretrained(tmp_path / "ckpt")
    assert (tmp_path / "ckpt" / "model.safetensors").is_file() and (tmp_path / "ckpt" / "README.md").is_file()
    loaded = RLPDPolicy.from_pretrained(tmp_path / "ckpt")
    assert not loaded.training
    assert torch.equal(loaded.select_action(obs), actions)
    for (k, a), (_, b) in zip(policy.state_dict().items(), loaded.state_dict().items()):
        assert torch.equal(a, b), k
    low, high = torch.tensor([-2.0, 0.0, 0.0, -0.5]), torch.tensor([2.0, 1.0, 3.0, 0.5])
    assert ((actions >= low) & (actions <= high)).all()
    sampled = policy.sample_action(obs, torch.Generator().manual_seed(0))
    assert ((sampled >= low) & (sampled <= high)).all() and not torch.equal(sampled, actions)


def test_a_checkpoint_saved_with_a_retired_option_still_loads(tmp_path):
    """Checkpoints from before the fused LayerNorm kernel was removed hold `fused_layernorm` in
    config.json."""
    import json

    policy = RLPDPolicy(_cfg(images=False))
    policy.save_pretrained(tmp_path / "old")
    config = tmp_path / "old" / "config.json"
    config.write_text(json.dumps({**json.loads(config.read_text()), "fused_layernorm": True}))
    loaded = RLPDPolicy.from_pretrained(tmp_path / "old")
    from lerobot.configs import PreTrainedConfig

    assert PreTrainedConfig.from_pretrained(tmp_path / "old").type == "rlpd"  # stock LeRobot's loader too
    assert loaded.config.actor_hidden_dims == policy.config.actor_hidden_dims
    for (k, a), (_, b) in zip(policy.state_dict().items(), loaded.state_dict().items()):
        assert torch.equal(a, b), k


def test_action_scaling_round_trip():
    policy = RLPDPolicy(_cfg())
    unit = torch.tensor([[-1.0, 0.0, 1.0, 0.5]])
    env = policy.to_env_action(unit)
    assert torch.allclose(env, torch.tensor([[-2.0, 0.5, 3.0, 0.25]]))
    assert torch.allclose(policy.to_unit_action(env), unit)
    assert policy.to_unit_action(torch.tensor([[9.0, -9.0, 1.5, 0.0]])).abs().max() <= 1.0  # clipped


def test_encoder_trained_by_critic_only_and_target_copy_is_separate():
    policy = RLPDPolicy(_cfg(images=True))
    learner = RLPDLearner(policy, seed=0)
    data = learner.prepare(_batch(8, True))
    enc_before = [p.detach().clone() for p in policy.encoder.parameters()]
    learner.actor_step(data)
    assert all(torch.equal(a, b) for a, b in zip(enc_before, policy.encoder.parameters()))  # actor detached
    tgt_before = [p.detach().clone() for p in policy.encoder_target.parameters()]
    learner.critic_step(data)
    moved = [not torch.equal(a, b) for a, b in zip(enc_before, policy.encoder.parameters())]
    assert all(moved)  # the critic trains the encoder
    for before, online, target in zip(
        tgt_before, policy.encoder.parameters(), policy.encoder_target.parameters()
    ):
        assert torch.allclose(target, before + 0.005 * (online - before), atol=1e-6)  # EMA, tau 0.005
    assert all(not p.requires_grad for p in policy.encoder_target.parameters())


def test_mobilenet_encoder_random_and_from_local_weights(tmp_path, caplog):
    from torchvision.models import mobilenet_v3_small

    with caplog.at_level("WARNING"):
        policy = RLPDPolicy(_cfg(images=True, image_encoder="mobilenet_v3_small", encoder_latent_dim=16))
    assert "randomly initialised" in caplog.text
    obs = _obs(2, True)
    assert policy.encode(obs).shape == (2, 16 + 9)
    net = mobilenet_v3_small(weights=None)
    torch.save(net.state_dict(), tmp_path / "mnv3.pth")
    loaded = RLPDPolicy(_cfg(images=True, image_encoder="mobilenet_v3_small",
                             pretrained_encoder_weights=str(tmp_path / "mnv3.pth")))
    w = net.features[0][0].weight
    assert torch.equal(loaded.encoder.trunk.features[0][0].weight, w)
    assert torch.equal(loaded.encoder_target.trunk.features[0][0].weight, w)
    with pytest.raises(FileNotFoundError, match="no such file"):
        RLPDPolicy(
            _cfg(images=True, image_encoder="mobilenet_v3_small", pretrained_encoder_weights="/nope.pth")
        )
    with pytest.raises(RuntimeError, match="local file"):
        RLPDPolicy(_cfg(images=True, image_encoder="mobilenet_v3_small",
                        pretrained_encoder_weights="hf://someone/weights/mnv3.pth"))


def test_model_card_and_offline_push(tmp_path):
    policy = RLPDPolicy(_cfg())
    card = policy.generate_model_card()
    assert "rlpd" in card.content and "observation.state" in card.content
    with pytest.raises(RuntimeError, match="HF_HUB_OFFLINE"):
        policy.push_to_hub("someone/rlpd-test")


def test_bad_config_names_the_field():
    with pytest.raises(ValueError, match="image_encoder"):
        _cfg(image_encoder="resnet")
    with pytest.raises(ValueError, match="action_low has 3 values"):
        RLPDPolicy(_cfg(action_low=[0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="num_min_qs"):
        _cfg(num_min_qs=11)
    with pytest.raises(ValueError, match="input_features needs"):
        RLPDPolicy(_cfg(input_features={}))


def test_learner_update_with_pixels_changes_the_policy():
    policy = RLPDPolicy(_cfg(images=True))
    learner = RLPDLearner(policy, seed=0)
    obs = _obs(3, True)
    policy.eval()
    before = policy.select_action(obs)
    info = learner.update(_batch(16, True))
    assert np.isfinite([info["critic_loss"], info["actor_loss"]]).all()
    policy.eval()
    assert not torch.equal(policy.select_action(obs), before)


def test_learner_resume_gives_identical_updates(tmp_path):
    policy = RLPDPolicy(_cfg())
    learner = RLPDLearner(policy, seed=0)
    learner.update(_batch(16, False))
    policy.save_pretrained(tmp_path / "p")
    state = copy.deepcopy(learner.state_dict())  # as if read back from disk (no shared tensors)
    resumed = RLPDLearner(RLPDPolicy.from_pretrained(tmp_path / "p"), seed=123)
    resumed.load_state_dict(state)
    batch = _batch(16, False)
    a, b = learner.update(batch), resumed.update(batch)
    assert a == b and resumed.num_updates == 2
    for (k, x), (_, y) in zip(policy.state_dict().items(), resumed.policy.state_dict().items()):
        assert torch.equal(x, y), k


def test_bf16_option_trains_with_float32_outputs():
    policy = RLPDPolicy(_cfg(images=True, bf16_matmul=True))
    z = policy.encode(_obs(4, True))
    assert z.dtype == torch.float32
    info = RLPDLearner(policy, seed=0).update(_batch(16, True))
    assert np.isfinite(info["critic_loss"]) and all(p.dtype == torch.float32 for p in policy.parameters())


def test_machine_tuning_keeps_freed_memory_in_the_heap():
    """Tuning a training process raises glibc's mmap/trim thresholds once, so the update loop stops
    page-faulting."""
    import platform
    import resource

    from reboot_lerobot.learner.machine_tuning import keep_freed_memory, tune_for_training

    tune_for_training(device="cpu")  # what an entry point does before it builds the learner
    RLPDLearner(RLPDPolicy(_cfg(images=False)), seed=0)
    on_glibc = platform.libc_ver()[0] == "glibc"
    assert keep_freed_memory() is on_glibc  # already set (idempotent); other libcs are left alone
    if not on_glibc:
        return
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(20):  # 2.6 MB blocks: above glibc's default 128 kB mmap threshold
        x = torch.empty(10, 256, 256)
        x.fill_(1.0)
        del x
    assert resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before < 20 * 640 // 2


@pytest.mark.parametrize("tau", [0.005, 0.25])
def test_encoder_and_critic_targets_move_by_exactly_tau(tau):
    policy = RLPDPolicy(_cfg(images=True, tau=tau))
    learner = RLPDLearner(policy, seed=0)
    data = learner.prepare(_batch(8, True))
    modules = [(policy.encoder, policy.encoder_target), (policy.critic, policy.critic_target)]
    before = [[p.detach().clone() for p in target.parameters()] for _, target in modules]
    learner.critic_step(data)
    for (online, target), old in zip(modules, before):
        for b, o, t in zip(old, online.parameters(), target.parameters()):
            torch.testing.assert_close(t, (1 - tau) * b + tau * o.detach(), rtol=0, atol=1e-7)


def test_networks_start_as_rlpd_default_init():
    """RLPD's default_init: Xavier-uniform kernels (bound sqrt(6 / (fan_in + fan_out))) and zero biases."""
    torch.manual_seed(0)
    policy = RLPDPolicy(_cfg(images=True, critic_hidden_dims=[256, 256], actor_hidden_dims=[256, 256]))
    kernels = [(m.weight, m.weight.shape[1], m.weight.shape[0], m.bias) for m in policy.actor.modules()
               if isinstance(m, torch.nn.Linear)]
    kernels += [
        (w, w.shape[0], w.shape[1], lin.bias[e])
        for lin in [*policy.critic.linears, policy.critic.head]
        for e, w in enumerate(lin.weight)
    ]
    conv = [m for m in policy.encoder.trunk.modules() if isinstance(m, torch.nn.Conv2d)]
    kernels += [
        (c.weight, c.weight[0].numel(), c.weight.shape[0] * c.weight[0, 0].numel(), c.bias) for c in conv
    ]
    kernels.append((policy.encoder.project.weight, policy.encoder.project.in_features,
                    policy.encoder.project.out_features, policy.encoder.project.bias))
    for w, fan_in, fan_out, b in kernels:
        w, b = w.detach(), b.detach()
        bound = (6.0 / (fan_in + fan_out)) ** 0.5
        assert float(w.abs().max()) <= bound + 1e-6
        # uniform on [-bound, bound]: its std is bound / sqrt(3), not an orthogonal init's
        if w.numel() > 1000:
            assert float(w.std()) == pytest.approx(bound / 3 ** 0.5, rel=0.1)
        assert not b.any()


def test_yaw_harmonics_make_a_symmetric_objects_yaw_periodic_features():
    """With env_state_yaw_harmonics=[3] the encoder appends sin/cos(3 yaw) of the object quaternion: two
    headings 120 degrees apart (the same 3-prong pose) give the same features, 60 degrees apart do not."""
    import math

    env = PolicyFeature(type=FeatureType.ENV, shape=(13,))
    policy = RLPDPolicy(_cfg(env_state_yaw_harmonics=[3], input_features={
        STATE: PolicyFeature(type=FeatureType.STATE, shape=(6,)), "observation.environment_state": env}))
    assert policy.encoder.output_dim == 6 + 13 + 2

    def features(yaw_deg: float) -> torch.Tensor:
        state = torch.zeros(1, 13)
        state[0, 3], state[0, 6] = math.cos(math.radians(yaw_deg) / 2), math.sin(math.radians(yaw_deg) / 2)
        return policy.encoder({STATE: torch.zeros(1, 6), "observation.environment_state": state})[0, -2:]

    torch.testing.assert_close(features(10.0), features(130.0), atol=1e-5, rtol=0)
    assert (features(10.0) - features(70.0)).abs().max() > 1.0
    with pytest.raises(ValueError, match=r"env_state_yaw_harmonics.*\[3:7\]"):
        RLPDPolicy(_cfg(env_state_yaw_harmonics=[3]))  # a 3-number environment state has no quaternion
    with pytest.raises(ValueError, match="env_state_yaw_harmonics"):
        _cfg(env_state_yaw_harmonics=[0])
