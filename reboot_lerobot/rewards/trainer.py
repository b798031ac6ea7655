"""Incremental VICE training (one classifier step per episode) and batched reward inference."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch
from lerobot_policy_vice import ViceRewardModel
from torch import Tensor

from reboot_lerobot.seeding import torch_generator

from .batches import concat_labelled, iter_chunks
from .metrics import separation_metrics

logger = logging.getLogger(__name__)

TRAINER_STATE_FILE = "vice_trainer_state.pt"
Batch = Mapping[str, np.ndarray | Tensor]


class ViceTrainer:
    """Owns the classifier's Adam optimiser and turns observation batches into updates, rewards and metrics.

    `update(goal_batch, replay_batch)` is one step of eq. (2) on goals (label 1) + replay samples (label 0);
    the paper uses 256 + 256 per step and one step per episode. `reward(obs)` is log p(goal | o) in eval mode.
    """

    def __init__(
        self,
        policy: ViceRewardModel,
        lr: float | None = None,
        device: str | torch.device | None = None,
        seed: int | None = None,
        batch_size: int = 256,
    ):
        if not isinstance(policy, ViceRewardModel):
            raise TypeError(f"ViceTrainer needs a ViceRewardModel, got {type(policy).__name__}.")
        self.device = torch.device(device or policy.config.device or "cpu")
        self.policy = policy.to(self.device)
        self.lr = float(lr if lr is not None else policy.config.learning_rate)
        self.optimizer = torch.optim.Adam(policy.get_optim_params(), lr=self.lr)
        # mixup and shifts, on the classifier's device
        self.generator = torch_generator(seed, "vice", self.device)
        self.batch_size = batch_size
        self.num_updates = 0

    @property
    def image_keys(self) -> list[str]:
        return self.policy.image_keys

    def update(self, goal_batch: Batch, replay_batch: Batch) -> dict[str, float]:
        """One Adam step on the regularised discriminator loss; returns its terms."""
        batch = concat_labelled(goal_batch, replay_batch, self.image_keys)
        batch = {k: v.to(self.device) for k, v in batch.items()}
        self.policy.train()
        loss, info = self.policy(batch, generator=self.generator)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.num_updates += 1
        info["vice_updates"] = self.num_updates
        return info

    @torch.inference_mode()
    def logits(self, obs_batch: Batch, batch_size: int | None = None) -> np.ndarray:
        was_training = self.policy.training
        self.policy.eval()
        try:
            out = [
                self.policy.logits({k: v.to(self.device) for k, v in chunk.items()}).float().cpu()
                for chunk in iter_chunks(obs_batch, self.image_keys, batch_size or self.batch_size)
            ]
        finally:
            self.policy.train(was_training)
        return torch.cat(out).numpy() if out else np.zeros(0, np.float32)

    def reward(self, obs_batch: Batch, batch_size: int | None = None) -> np.ndarray:
        """log p(goal | o) = log sigmoid(logit) per observation, float32 (N,). Pass next observations."""
        logits = torch.from_numpy(self.logits(obs_batch, batch_size))
        return torch.nn.functional.logsigmoid(logits).numpy()

    def evaluate(self, goal: Batch, non_goal: Batch, batch_size: int | None = None) -> dict[str, float]:
        """Accuracy (p >= 0.5 means goal) and ROC-AUC on frames the classifier did not train on."""
        return separation_metrics(self.logits(goal, batch_size), self.logits(non_goal, batch_size))

    # ---------------------------------------------------------------- persistence

    def save(self, directory: str | Path) -> Path:
        """A LeRobot checkpoint (`config.json`, `model.safetensors`) plus the optimiser state for resuming."""
        directory = Path(directory)
        self.policy.save_pretrained(directory)
        torch.save(
            {"optimizer": self.optimizer.state_dict(), "num_updates": self.num_updates, "lr": self.lr},
            directory / TRAINER_STATE_FILE,
        )
        return directory

    @classmethod
    def load(cls, directory: str | Path, device: str | None = None, seed: int | None = None) -> ViceTrainer:
        """Resume from `save`: weights from the checkpoint, optimiser state when it was saved alongside."""
        policy = ViceRewardModel.from_pretrained(str(directory))
        state_file = Path(directory) / TRAINER_STATE_FILE
        state = (
            torch.load(state_file, map_location="cpu", weights_only=True) if state_file.is_file() else None
        )
        trainer = cls(policy, lr=state["lr"] if state else None, device=device, seed=seed)
        if state:
            trainer.optimizer.load_state_dict(state["optimizer"])
            trainer.num_updates = int(state["num_updates"])
        return trainer

    def push_to_hub(self, repo_id: str, **kwargs) -> str:
        """Upload the checkpoint like any LeRobot policy; offline this fails at once with a clear message."""
        return self.policy.push_to_hub(repo_id, **kwargs)
