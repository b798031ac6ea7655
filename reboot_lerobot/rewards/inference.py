"""`load_vice(path)`: a frozen classifier checkpoint as the reward callable the data layer's freezer calls;
`load_reward_fn(checkpoint)` adds the provenance `freeze_rewards` records."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np
from huggingface_hub.constants import SAFETENSORS_SINGLE_FILE
from lerobot_policy_vice import ViceRewardModel

from reboot_lerobot.data.freeze import checkpoint_sha256

from .trainer import Batch, ViceTrainer


class ViceReward:
    """`reward_fn(obs_batch) -> np.ndarray (N,)` of log p(goal | o), batched, eval mode, no grad."""

    def __init__(
        self, policy: ViceRewardModel, source: str, device: str | None = None, batch_size: int = 256
    ):
        self._trainer = ViceTrainer(policy, device=device, batch_size=batch_size)
        self.policy = self._trainer.policy.eval()
        self.source = source
        self.batch_size = batch_size

    @property
    def image_keys(self) -> list[str]:
        return self.policy.image_keys

    def __call__(self, obs_batch: Batch) -> np.ndarray:
        return self._trainer.reward(obs_batch, self.batch_size)

    def logits(self, obs_batch: Batch) -> np.ndarray:
        return self._trainer.logits(obs_batch, self.batch_size)

    @property
    def provenance(self) -> dict[str, str]:
        """Which classifier produced the rewards: its path or repo id and the sha256 of its weights."""
        return {"vice_checkpoint": self.source, "vice_sha256": _weights_sha256(self.policy)}


def _weights_sha256(policy: ViceRewardModel) -> str:
    digest = hashlib.sha256()
    for name, tensor in sorted(policy.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def load_vice(path: str | Path, device: str | None = None, batch_size: int = 256) -> ViceReward:
    """Load a VICE checkpoint (local folder with `config.json` + `model.safetensors`, or a Hub repo id)."""
    local = Path(path)
    if local.exists() and not (local / SAFETENSORS_SINGLE_FILE).is_file():
        raise FileNotFoundError(f"{local} is not a VICE checkpoint: {SAFETENSORS_SINGLE_FILE} is missing.")
    if local.exists():
        from reboot_lerobot.data.readable import check_pretrained

        check_pretrained(
            local, "retrain it with reboot-train-vice, or restore it from a copy (e.g. the Hub's)"
        )
    policy = ViceRewardModel.from_pretrained(str(path))
    if device is not None:
        policy.config.device = device
    return ViceReward(policy, source=str(path), device=device, batch_size=batch_size)


def load_reward_fn(checkpoint: str | Path) -> tuple[ViceReward, dict[str, Any]]:
    """A VICE checkpoint (folder or Hub id) as a reward callable, plus its provenance for `freeze_rewards`."""
    fn = load_vice(checkpoint)
    path = Path(checkpoint)
    sha = checkpoint_sha256(path) if path.exists() else fn.provenance.get("vice_sha256", "")
    return fn, {
        "checkpoint_id": str(checkpoint),
        "sha256": sha,
        "weights_sha256": fn.provenance.get("vice_sha256"),
    }
