"""Config of `resetbc` (`--policy.type=resetbc`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import NormalizationMode
from lerobot.optim.optimizers import AdamWConfig


@PreTrainedConfig.register_subclass("resetbc")
@dataclass
class ResetBCConfig(PreTrainedConfig):
    """Per camera a 4-layer CNN with spatial-softmax keypoints (where things are is what a pick-up needs), joined
    with the proprioceptive state, then an MLP that predicts a chunk of absolute 19-D actions (L1 loss).

    ACT's ResNet-18 + transformer is ~50 M parameters and trains ~1 step/s on a 2-core CPU; this is ~0.3 M and
    trains tens of steps per second, which is what lets the two reset policies be trained on the workstation.
    """  # noqa: E501

    n_obs_steps: int = 1
    chunk_size: int = 10
    n_action_steps: int = 5
    conv_channels: int = 32
    keypoints: int = 32
    hidden_dim: int = 256
    dropout: float = 0.1
    random_shift_pad: int = 4  # DrQ-style augmentation while training (0 = off)
    optimizer_lr: float = 1e-3
    optimizer_weight_decay: float = 1e-4
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,  # images arrive in [0, 1]
            "STATE": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 1 <= self.n_action_steps <= self.chunk_size:
            raise ValueError(f"policy.n_action_steps={self.n_action_steps} must be in 1..chunk_size "
                             f"({self.chunk_size})")
        if self.n_obs_steps != 1:
            raise ValueError("policy.n_obs_steps must be 1 for resetbc")

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(lr=self.optimizer_lr, weight_decay=self.optimizer_weight_decay)

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        if self.robot_state_feature is None and not self.image_features:
            raise ValueError("resetbc needs observation.state and/or camera images among the input features")
        if self.action_feature is None:
            raise ValueError("resetbc needs an 'action' output feature")

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(self.chunk_size))

    @property
    def reward_delta_indices(self) -> None:
        return None
