"""ViceTrainer: incremental updates, batched rewards, evaluation, LeRobot checkpoint round trip, load_vice."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from lerobot_policy_vice import ViceConfig, ViceRewardModel

from reboot_lerobot.rewards import ViceReward, ViceTrainer, load_vice

KEYS = ("observation.images.overhead", "observation.images.palm")


def _obs(n: int, seed: int, size: int = 64) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {k: rng.integers(0, 256, (n, 3, size, size), dtype=np.uint8) for k in KEYS}


@pytest.fixture
def trainer() -> ViceTrainer:
    torch.manual_seed(0)
    cfg = ViceConfig(
        cameras=["overhead", "palm"], image_size=64, width_mult=0.25, hidden_dim=32, device="cpu"
    )
    return ViceTrainer(ViceRewardModel(cfg), seed=0)


def test_update_steps_the_optimiser_once(trainer):
    before = [p.detach().clone() for p in trainer.policy.head.parameters()]
    info = trainer.update(_obs(6, 1), _obs(6, 2))
    assert set(info) >= {"loss", "bce", "gradient_penalty", "mixup_lambda", "vice_updates"}
    assert np.isfinite(info["loss"]) and info["vice_updates"] == 1 == trainer.num_updates
    assert all(not torch.equal(a, b) for a, b in zip(before, trainer.policy.head.parameters()))
    with pytest.raises(ValueError, match="goals and replay"):
        trainer.update(_obs(0, 1), _obs(4, 2))
    with pytest.raises(KeyError, match="observation.images.palm"):
        trainer.update({KEYS[0]: _obs(2, 1)[KEYS[0]]}, _obs(2, 2))


def test_reward_is_batched_eval_mode_log_prob(trainer):
    trainer.update(_obs(4, 1), _obs(4, 2))
    obs = _obs(10, 3)
    r_all = trainer.reward(obs, batch_size=10)
    r_chunks = trainer.reward(obs, batch_size=3)
    assert r_all.shape == (10,) and r_all.dtype == np.float32 and (r_all <= 0).all()
    assert np.allclose(r_all, r_chunks, atol=1e-5)  # eval mode: no dropout, running BatchNorm statistics
    assert trainer.policy.training  # restored after inference
    logits = trainer.logits(obs)
    assert np.allclose(r_all, torch.nn.functional.logsigmoid(torch.from_numpy(logits)).numpy(), atol=1e-6)
    torch_obs = {k: torch.from_numpy(v) for k, v in obs.items()}
    assert np.allclose(trainer.reward(torch_obs), r_all, atol=1e-5)


def test_evaluate_reports_accuracy_and_auc(trainer):
    m = trainer.evaluate(_obs(5, 4), _obs(7, 5))
    assert 0.0 <= m["accuracy"] <= 1.0 and 0.0 <= m["roc_auc"] <= 1.0
    assert m["n_goal"] == 5 and m["n_non_goal"] == 7


def test_save_from_pretrained_round_trip_gives_identical_rewards(trainer, tmp_path):
    for seed in range(3):
        trainer.update(_obs(4, seed), _obs(4, seed + 10))
    obs = _obs(8, 99)
    expected = trainer.reward(obs)
    ckpt = trainer.save(tmp_path / "vice")
    assert (ckpt / "config.json").is_file() and (ckpt / "model.safetensors").is_file()
    assert json.loads((ckpt / "config.json").read_text())["type"] == "vice"

    policy = ViceRewardModel.from_pretrained(ckpt)
    assert not policy.training
    assert np.array_equal(ViceTrainer(policy).reward(obs), expected)

    reward_fn = load_vice(ckpt)
    assert isinstance(reward_fn, ViceReward)
    assert np.array_equal(reward_fn(obs), expected)
    prov = reward_fn.provenance
    assert prov["vice_checkpoint"] == str(ckpt) and len(prov["vice_sha256"]) == 64

    resumed = ViceTrainer.load(ckpt, seed=0)
    assert resumed.num_updates == 3
    assert np.array_equal(resumed.reward(obs), expected)
    a, b = trainer.optimizer.state_dict()["state"], resumed.optimizer.state_dict()["state"]
    assert a.keys() == b.keys() and all(torch.equal(a[k]["exp_avg"], b[k]["exp_avg"]) for k in a)
    resumed.update(_obs(4, 7), _obs(4, 8))  # the resumed optimiser keeps working


def test_load_vice_and_push_fail_clearly(trainer, tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="model.safetensors"):
        load_vice(tmp_path / "empty")
    with pytest.raises(RuntimeError, match="HF_HUB_OFFLINE"):
        trainer.push_to_hub("someone/vice-test")
    with pytest.raises(RuntimeError, match="HF_HUB_OFFLINE"):
        trainer.policy.push_to_hub("someone/vice-test")
