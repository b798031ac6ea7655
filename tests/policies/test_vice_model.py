"""The VICE model: shapes for one/two cameras at 64/128 px, inputs, weights loading, LeRobot plugin wiring."""

from __future__ import annotations

import logging

import pytest
import torch
import torchvision
from lerobot_policy_vice import ViceConfig, ViceRewardModel, make_vice_pre_post_processors
from safetensors.torch import save_file


def _batch(cameras, n, size, dtype=torch.uint8):
    g = torch.Generator().manual_seed(0)
    imgs = torch.randint(0, 256, (n, 3, size, size), generator=g, dtype=torch.uint8)
    return {
        f"observation.images.{c}": (imgs if dtype == torch.uint8 else imgs.float() / 255) for c in cameras
    }


@pytest.mark.parametrize(
    ("cameras", "size", "shared"),
    [
        (["overhead"], 64, False),
        (["overhead", "palm"], 64, False),
        (["palm"], 128, False),
        (["overhead", "palm"], 128, True),
    ],
)
def test_shapes_for_cameras_and_sizes(cameras, size, shared):
    policy = ViceRewardModel(
        ViceConfig(cameras=cameras, image_size=size, shared_encoder=shared, device="cpu")
    ).eval()
    fmap = -(-size // 32)  # MobileNetV3-Small: stride 32, 576 channels
    assert policy.embedding_dim == len(cameras) * 576 * 8
    assert all(tuple(s.kernel.shape) == (576, fmap, fmap, 8) for s in policy.spatial.values())
    assert len(policy.encoders) == (1 if shared else len(cameras))
    with torch.no_grad():
        logits = policy.logits(_batch(cameras, 3, size))
        reward = policy.goal_log_prob(_batch(cameras, 3, size))
    assert logits.shape == (3,) and reward.shape == (3,) and (reward <= 0).all()


def test_uint8_and_float_inputs_agree_and_bad_inputs_are_named():
    policy = ViceRewardModel(
        ViceConfig(cameras=["overhead"], image_size=64, width_mult=0.25, device="cpu")
    ).eval()
    with torch.no_grad():
        a = policy.logits(_batch(["overhead"], 2, 64))
        b = policy.logits(_batch(["overhead"], 2, 64, torch.float32))
    assert torch.allclose(a, b, atol=1e-5)
    with pytest.raises(ValueError, match="built for"):
        policy.logits(_batch(["overhead"], 2, 96))
    with pytest.raises(KeyError, match="observation.images.overhead"):
        policy.logits(_batch(["palm"], 2, 64))
    with pytest.raises(ValueError, match="channels first"):
        policy.logits({"observation.images.overhead": torch.zeros(2, 64, 64, 3, dtype=torch.uint8)})


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="mixup_alpha"):
        ViceConfig(mixup_alpha=-1.0, device="cpu")
    with pytest.raises(ValueError, match="embedding_dropout"):
        ViceConfig(embedding_dropout=1.5, device="cpu")
    with pytest.raises(ValueError, match="cameras"):
        ViceConfig(cameras=[], device="cpu")
    with pytest.raises(ValueError, match="32 px"):
        ViceRewardModel(ViceConfig(image_size=16, device="cpu"))


def test_random_init_logs_and_local_imagenet_file_loads(tmp_path, caplog):
    with caplog.at_level(logging.INFO, logger="lerobot_policy_vice.modeling_vice"):
        ViceRewardModel(ViceConfig(cameras=["overhead"], image_size=64, device="cpu"))
    assert "random initialisation" in caplog.text

    torch.manual_seed(1)
    reference = torchvision.models.mobilenet_v3_small(weights=None)
    pth = tmp_path / "mobilenet_v3_small.pth"
    torch.save(reference.state_dict(), pth)  # the full torchvision state dict, classifier included
    st = tmp_path / "features.safetensors"
    save_file({k: v.contiguous() for k, v in reference.features.state_dict().items()}, str(st))
    for path in (pth, st):
        policy = ViceRewardModel(
            ViceConfig(
                cameras=["overhead", "palm"], image_size=64, pretrained_weights=str(path), device="cpu"
            )
        )
        for enc in policy.encoders.values():
            for (name, p), q in zip(enc.state_dict().items(), reference.features.state_dict().values()):
                assert torch.equal(p, q), name
    with pytest.raises(FileNotFoundError, match="pretrained_weights"):
        ViceRewardModel(
            ViceConfig(
                cameras=["overhead"], image_size=64, pretrained_weights=str(tmp_path / "no.pth"), device="cpu"
            )
        )
    with pytest.raises(ValueError, match="width_mult"):
        ViceRewardModel(
            ViceConfig(
                cameras=["overhead"], image_size=64, width_mult=0.5, pretrained_weights=str(pth), device="cpu"
            )
        )


def test_hub_weights_are_never_fetched_offline(monkeypatch):
    from huggingface_hub import constants

    # what HF_HUB_OFFLINE=1 sets at huggingface_hub's import
    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", True)
    cfg = ViceConfig(
        cameras=["overhead"], image_size=64, pretrained_weights="hf://someone/weights/mnv3.pth", device="cpu"
    )
    with pytest.raises(RuntimeError, match="HF_HUB_OFFLINE"):
        ViceRewardModel(cfg)


def test_hub_weights_spec_is_parsed_and_downloaded_when_online(tmp_path, monkeypatch):
    import huggingface_hub
    from lerobot_policy_vice import modeling_vice

    torch.manual_seed(2)
    reference = torchvision.models.mobilenet_v3_small(weights=None)
    torch.save(reference.state_dict(), tmp_path / "mnv3.pth")
    calls = []

    def fake_download(repo_id, filename, **kwargs):
        calls.append((repo_id, filename))
        return str(tmp_path / "mnv3.pth")

    monkeypatch.setattr(modeling_vice, "hub_offline", lambda: False)
    monkeypatch.setattr(huggingface_hub, "hf_hub_download", fake_download)
    spec = "hf://someone/weights/torchvision/mnv3.pth"
    policy = ViceRewardModel(
        ViceConfig(cameras=["overhead"], image_size=64, pretrained_weights=spec, device="cpu")
    )
    assert calls == [("someone/weights", "torchvision/mnv3.pth")]
    enc = policy.encoders["overhead"].state_dict()
    assert all(torch.equal(enc[k], v) for k, v in reference.features.state_dict().items())


def test_freeze_encoder_keeps_it_in_eval_and_out_of_the_optimiser():
    policy = ViceRewardModel(
        ViceConfig(cameras=["overhead"], image_size=64, width_mult=0.25, freeze_encoder=True, device="cpu")
    )
    policy.train()
    assert not any(m.training for m in policy.encoders.modules())
    assert policy.head.training
    ids = {id(p) for p in policy.get_optim_params()}
    assert not any(id(p) in ids for p in policy.encoders.parameters())


def test_lerobot_resolves_the_reward_model_by_convention():
    from lerobot.configs.rewards import RewardModelConfig
    from lerobot.rewards import (
        get_reward_model_class,
        make_reward_model_config,
        make_reward_pre_post_processors,
    )

    assert get_reward_model_class("vice") is ViceRewardModel
    cfg = make_reward_model_config("vice", cameras=["overhead"], image_size=64, device="cpu")
    assert (
        isinstance(cfg, ViceConfig)
        and cfg.type == "vice"
        and RewardModelConfig.get_choice_class("vice") is ViceConfig
    )
    pre, post = make_reward_pre_post_processors(cfg)
    pre2, _ = make_vice_pre_post_processors(cfg)
    assert type(pre) is type(pre2)
    batch = _batch(["overhead"], 2, 64)
    out = pre(batch)
    assert torch.equal(out["observation.images.overhead"], batch["observation.images.overhead"])
    assert not hasattr(ViceRewardModel, "select_action") and ViceRewardModel(cfg).is_trainable


def test_stock_make_reward_model_loads_a_saved_classifier(tmp_path):
    from lerobot.configs.rewards import RewardModelConfig
    from lerobot.rewards import make_reward_model

    model = ViceRewardModel(
        ViceConfig(cameras=["overhead"], image_size=64, width_mult=0.25, device="cpu")
    ).eval()
    model.save_pretrained(tmp_path / "vice")
    cfg = RewardModelConfig.from_pretrained(tmp_path / "vice")
    cfg.pretrained_path = str(tmp_path / "vice")
    loaded = make_reward_model(cfg)
    batch = _batch(["overhead"], 3, 64)
    reward = loaded.compute_reward(batch)
    assert reward.shape == (3,) and bool((reward <= 0).all())
    assert torch.allclose(reward, model.goal_log_prob(batch))


def test_a_policy_era_checkpoint_loads_and_converts(tmp_path):
    import json

    from draccus.utils import DraccusException
    from lerobot.configs.rewards import RewardModelConfig
    from lerobot_policy_vice.legacy import convert_checkpoint

    model = ViceRewardModel(
        ViceConfig(cameras=["overhead"], image_size=64, width_mult=0.25, device="cpu")
    ).eval()
    old = tmp_path / "old"
    model.save_pretrained(old)
    raw = json.loads((old / "config.json").read_text())
    # what PreTrainedConfig wrote besides the reward-model fields
    raw.update(n_obs_steps=1, normalization_mapping={"VISUAL": "IDENTITY"}, use_amp=False, use_peft=False)
    (old / "config.json").write_text(json.dumps(raw))
    batch = _batch(["overhead"], 2, 64)
    assert torch.allclose(
        ViceRewardModel.from_pretrained(old).compute_reward(batch), model.compute_reward(batch)
    )
    with pytest.raises(DraccusException):
        RewardModelConfig.from_pretrained(old)  # stock LeRobot needs the conversion
    new = convert_checkpoint(old, tmp_path / "new")
    assert RewardModelConfig.from_pretrained(new).type == "vice"
    assert torch.allclose(
        ViceRewardModel.from_pretrained(new).compute_reward(batch), model.compute_reward(batch)
    )
