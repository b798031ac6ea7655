"""`ResetBCPolicy`: CNN keypoints per camera + state -> MLP -> a chunk of actions, executed n_action_steps at
a time."""

from __future__ import annotations

from collections import deque

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor, nn

from .configuration_resetbc import ResetBCConfig

ACTION = "action"
STATE = "observation.state"


class SpatialSoftmax(nn.Module):
    """Expected (x, y) image position of each feature channel: 2 numbers per keypoint."""

    def forward(self, x: Tensor) -> Tensor:
        b, c, h, w = x.shape
        attn = torch.softmax(x.flatten(2), dim=-1).view(b, c, h, w)
        ys = torch.linspace(-1, 1, h, device=x.device, dtype=x.dtype)
        xs = torch.linspace(-1, 1, w, device=x.device, dtype=x.dtype)
        return torch.cat([(attn.sum(2) * xs).sum(-1), (attn.sum(3) * ys).sum(-1)], dim=1)


class CameraEncoder(nn.Module):
    def __init__(self, channels: int, keypoints: int):
        super().__init__()
        c = channels
        self.net = nn.Sequential(
            nn.Conv2d(3, c // 2, 5, stride=2, padding=2), nn.ReLU(),
            nn.Conv2d(c // 2, c, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(c, c, 3, stride=1, padding=1), nn.ReLU(),
            nn.Conv2d(c, keypoints, 1),
        )
        self.pool = SpatialSoftmax()

    def forward(self, img: Tensor) -> Tensor:
        return self.pool(self.net(img * 2.0 - 1.0))


def random_shift(img: Tensor, pad: int) -> Tensor:
    """Replicate-pad then crop back at a random offset per sample (DrQ)."""
    b, _, h, w = img.shape
    padded = F.pad(img, (pad, pad, pad, pad), mode="replicate")
    dx = torch.randint(0, 2 * pad + 1, (b,), device=img.device)
    dy = torch.randint(0, 2 * pad + 1, (b,), device=img.device)
    rows = (torch.arange(h, device=img.device)[None, :] + dy[:, None])[:, None, :, None]
    cols = (torch.arange(w, device=img.device)[None, :] + dx[:, None])[:, None, None, :]
    bidx = torch.arange(b, device=img.device)[:, None, None, None]
    cidx = torch.arange(img.shape[1], device=img.device)[None, :, None, None]
    return padded[bidx, cidx, rows, cols]


class ResetBCPolicy(PreTrainedPolicy):
    config_class = ResetBCConfig
    name = "resetbc"

    def __init__(self, config: ResetBCConfig, **kwargs):  # make_policy passes dataset_stats / dataset_meta
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.image_keys = sorted(config.image_features)
        self.encoders = nn.ModuleDict(
            {
                k.replace(".", "_"): CameraEncoder(config.conv_channels, config.keypoints)
                for k in self.image_keys
            }
        )
        state_dim = config.robot_state_feature.shape[0] if config.robot_state_feature else 0
        self.action_dim = config.action_feature.shape[0]
        in_dim = state_dim + 2 * config.keypoints * len(self.image_keys)
        h = config.hidden_dim
        self.head = nn.Sequential(
            nn.Linear(in_dim, h), nn.LayerNorm(h), nn.ReLU(), nn.Dropout(config.dropout),
            nn.Linear(h, h), nn.ReLU(),
            nn.Linear(h, config.chunk_size * self.action_dim),
        )
        self.reset()

    def get_optim_params(self) -> dict:
        return self.parameters()

    def reset(self) -> None:
        self._queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)

    def _features(self, batch: dict[str, Tensor]) -> Tensor:
        parts = []
        if self.config.robot_state_feature is not None:
            parts.append(batch[STATE])
        for k in self.image_keys:
            img = batch[k]
            if self.training and self.config.random_shift_pad > 0:
                img = random_shift(img, self.config.random_shift_pad)
            parts.append(self.encoders[k.replace(".", "_")](img))
        return torch.cat(parts, dim=-1)

    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        out = self.head(self._features(batch))
        return out.view(-1, self.config.chunk_size, self.action_dim)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        self.eval()
        if not self._queue:
            chunk = self.predict_action_chunk(batch)[:, : self.config.n_action_steps]
            self._queue.extend(chunk.transpose(0, 1))
        return self._queue.popleft()

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        pred = self.predict_action_chunk(batch)
        target = batch[ACTION]
        err = F.l1_loss(pred, target, reduction="none").mean(-1)
        if "action_is_pad" in batch:
            keep = (~batch["action_is_pad"]).float()
            loss = (err * keep).sum() / keep.sum().clamp_min(1.0)
        else:
            loss = err.mean()
        return loss, {"l1": float(loss.detach())}
