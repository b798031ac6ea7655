"""Configuration of the VICE goal classifier (REBOOT appendix, "VICE Classifier Hyperparameters")."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.rewards import RewardModelConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.optim import AdamConfig, LRSchedulerConfig, OptimizerConfig

IMAGE_KEY_PREFIX = "observation.images."
# The classifier's only output: one goal logit per observation (LeRobot wants an output feature declared).
LOGIT_KEY = "vice.logit"


@RewardModelConfig.register_subclass("vice")
@dataclass
class ViceConfig(RewardModelConfig):
    """Goal-image classifier whose log-probability is the RL reward: a LeRobot reward model, type `vice`.

    Inputs are the dataset's camera keys (`observation.images.<camera>`, uint8 or float [0, 1], channels first).
    When `input_features` is left empty it is filled from `cameras` and `image_size`, so
    `ViceConfig(cameras=["overhead"], image_size=64)` is a complete configuration.
    """  # noqa: E501

    cameras: list[str] = field(default_factory=lambda: ["overhead", "palm"])
    image_size: int = 128

    # Encoder: torchvision MobileNetV3-Small `features`, one per camera unless shared (then a learned
    # per-camera embedding is added to the feature map so the head can tell the views apart).
    shared_encoder: bool = False
    width_mult: float = 1.0
    # A torchvision state dict (the full `mobilenet_v3_small` one or just its `features.*`), either a local
    # file or `hf://<repo_id>/<filename>` on the Hub. None: random initialisation.
    pretrained_weights: str | None = None
    freeze_encoder: bool = False
    # torchvision's MobileNetV3 uses BatchNorm momentum 0.01; the classifier is refitted on a moving replay
    # distribution (and often starts from random weights here), so the eval-mode statistics must follow
    # faster.
    bn_momentum: float = 0.1

    # Head (paper table): learned spatial embedding -> Dropout(0.5) -> FC(256) -> LeakyReLU -> Dropout(0.1) ->
    # FC(1).
    spatial_features: int = 8
    embedding_dropout: float = 0.5
    hidden_dim: int = 256
    head_dropout: float = 0.1

    # Loss, eq. (2): mixup alpha, label smoothing, gradient-penalty weight, DrQ shift.
    mixup_alpha: float = 1.0
    label_smoothing: float = 0.2
    gradient_penalty_weight: float = 10.0
    augmentation_pad: int = 4

    # Optimiser (paper: Adam 3e-4, one step per episode on 256 goals + 256 replay samples, which the caller
    # draws).
    learning_rate: float = 3e-4

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.input_features:
            if not self.cameras:
                raise ValueError("ViceConfig.cameras is empty: name at least one camera, e.g. ['overhead'].")
            self.input_features = {
                f"{IMAGE_KEY_PREFIX}{cam}": PolicyFeature(
                    type=FeatureType.VISUAL, shape=(3, self.image_size, self.image_size)
                )
                for cam in self.cameras
            }
        if not self.output_features:
            self.output_features = {LOGIT_KEY: PolicyFeature(type=FeatureType.REWARD, shape=(1,))}
        for name, low, high in (
            ("embedding_dropout", 0.0, 1.0),
            ("head_dropout", 0.0, 1.0),
            ("label_smoothing", 0.0, 1.0),
        ):
            value = getattr(self, name)
            if not low <= value < high:
                raise ValueError(f"ViceConfig.{name}={value} must be in [{low}, {high}).")
        if self.mixup_alpha < 0:
            raise ValueError(f"ViceConfig.mixup_alpha={self.mixup_alpha} must be >= 0 (0 disables mixup).")
        if not self.gradient_penalty_weight >= 0:  # also refuses NaN
            raise ValueError(
                f"ViceConfig.gradient_penalty_weight={self.gradient_penalty_weight} must be >= 0 (0 disables "
                "it)."
            )
        if self.augmentation_pad < 0:
            raise ValueError(
                f"ViceConfig.augmentation_pad={self.augmentation_pad} must be >= 0 (0 disables it)."
            )
        if self.width_mult <= 0:
            raise ValueError(f"ViceConfig.width_mult={self.width_mult} must be > 0.")

    @property
    def image_keys(self) -> list[str]:
        return [k for k, f in self.input_features.items() if f.type is FeatureType.VISUAL]

    def get_optimizer_preset(self) -> OptimizerConfig:
        return AdamConfig(lr=self.learning_rate, weight_decay=0.0, grad_clip_norm=0.0)

    def get_scheduler_preset(self) -> LRSchedulerConfig | None:
        return None

    def validate_features(self) -> None:
        keys = self.image_keys
        if not keys:
            raise ValueError(
                "ViceConfig.input_features has no image feature: add 'observation.images.<camera>' entries "
                "(or leave input_features empty and set cameras/image_size)."
            )
        for key in keys:
            shape = tuple(self.input_features[key].shape)
            if len(shape) != 3 or shape[0] != 3:
                raise ValueError(f"ViceConfig.input_features[{key!r}].shape={shape}: expected (3, H, W).")
            if min(shape[1:]) < 32:
                raise ValueError(
                    f"ViceConfig.input_features[{key!r}].shape={shape}: images must be at least 32 px "
                    "(MobileNetV3 has stride 32)."
                )
