"""RLPD policy configuration (`--policy.type=rlpd`).

Defaults follow ikostrikov/rlpd and the REBOOT paper's "Shared RL Hyperparameters" table; the few fields that
RLPD sets differently for pixels (initial temperature) resolve from the input features when left `None`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.configs.types import FeatureType
from lerobot.optim import MultiAdamConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

IMAGE_ENCODERS = ("drq", "mobilenet_v3_small")

# Why stock lerobot-train cannot train RLPD, and what to run instead (the project's console scripts).
LEROBOT_TRAIN_REFUSAL = (
    "lerobot-train --policy.type=rlpd: RLPD learns online, from its own replay mixed 50/50 with prior data, "
    "so it "
    "has no offline lerobot-train loop; train it with reboot-train (the REBOOT loop on the simulated or real "
    "hand), e.g. `reboot-train --task=three_prong_pose_a --reward.type=ground_truth "
    "--output_dir=outputs/train/pose_a`, or reboot-rl-gym on a Gymnasium task, e.g. "
    "`reboot-rl-gym --env=RebootHand/ThreeProngPoseA-v0 --steps=5000`"
)


class LeRobotTrainRefused(SystemExit):
    """Raised where lerobot-train asks RLPD for an offline training step: exits with one line, no
    traceback."""

    def __init__(self) -> None:
        super().__init__(LEROBOT_TRAIN_REFUSAL)


@PreTrainedConfig.register_subclass("rlpd")
@dataclass
class RLPDConfig(PreTrainedConfig):
    """Actor, critic ensemble, encoder and update hyperparameters of RLPD.

    Observation keys come from `input_features`: `observation.state`, `observation.environment_state` (both
    optional, concatenated) and any number of `observation.images.*` cameras (uint8 or [0, 1] float, CHW).
    """

    # RL learns from raw observations; the policy scales actions to the bounds itself (`action_low/high`).
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.IDENTITY,
            "ENV": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.IDENTITY,
        }
    )
    device: str | None = "cpu"

    # Action space bounds (env units). None = [-1, 1] on every dimension.
    action_low: list[float] | None = None
    action_high: list[float] | None = None

    # Actor: tanh-squashed Gaussian with a state-dependent, clipped log-std.
    actor_hidden_dims: list[int] = field(default_factory=lambda: [256, 256])
    log_std_min: float = -20.0
    log_std_max: float = 2.0

    # Critics: one batched ensemble, Dense -> LayerNorm -> ReLU per hidden layer, each member its own
    # LayerNorm.
    critic_hidden_dims: list[int] = field(default_factory=lambda: [256, 256])
    num_critics: int = 10
    num_min_qs: int = 2  # target = min over this many members drawn without replacement each critic step
    critic_layer_norm: bool = True
    # Opt-in bfloat16 autocast of the critic hidden GEMMs and the encoder convs (float32 master weights;
    # LayerNorm, ReLU, the Q head and the encoder projection stay float32): ~3x faster kernels on
    # AVX512-BF16/AMX CPUs.
    bf16_matmul: bool = False

    # sin(k yaw), cos(k yaw) of the object's yaw (the quaternion w, x, y, z at environment_state[3:7])
    # appended for each k: a k-fold symmetric object's goal angle is periodic in yaw with period 360/k
    # degrees, a function an MLP reads off these linearly but must otherwise build from the quaternion (the
    # 3-prong: [3]). Empty: none (the paper's learner reads images).
    env_state_yaw_harmonics: list[int] = field(default_factory=list)

    # Retired: the hand-written LayerNorm + ReLU CPU kernel (removed 2026-12-20; no default path gained from
    # it). Kept as a field so that checkpoints saved with it load in stock LeRobot too (lerobot-eval, a Hub
    # repo id); any value is accepted and ignored: the kernel changed speed, never the weights.
    fused_layernorm: bool = False

    # Image encoder shared by actor (detached) and critic; the target critic has an EMA copy.
    image_encoder: str = "drq"
    encoder_latent_dim: int = 50  # Dense(latent) + LayerNorm + tanh after the conv trunk (RLPD/DrQ: 50)
    drq_channels: int = 32
    # RLPD's pixel config (configs/drq_config.py) uses strides (2, 2, 2, 2), VALID padding: a 64 px image ends
    # as a 3x3 map. Here the last stride is 1 (a 5x5 map at 64 px, 13x13 at 128 px). RLPD's D4PG encoder class
    # defaults to (2, 1, 1, 1), which its pixel config overrides.
    drq_strides: list[int] = field(default_factory=lambda: [2, 2, 2, 1])
    # MobileNetV3-Small: weights from a local .pth/.safetensors file or "hf://<repo_id>/<filename>"; None =
    # random.
    pretrained_encoder_weights: str | None = None
    freeze_pretrained_encoder: bool = False
    spatial_embedding_features: int = 8

    # Update (RLPD): UTD critic steps, then one actor and one temperature step.
    discount: float = 0.99
    tau: float = 0.005
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    temperature_lr: float = 3e-4
    batch_size: int = 256
    utd_ratio: int = 4
    init_temperature: float | None = None  # None: 1.0 state-only, 0.1 with images (RLPD)
    target_entropy: float | None = None  # None: -|A| / 2
    backup_entropy: bool = True  # turn off for classifier (VICE) rewards
    # None: a termination bootstraps zero (RLPD, Gymnasium tasks). A number: the lowest reward a
    # non-terminated transition counts with (lower ones are clipped up to it), and a termination (REBOOT: a
    # drop) enters an absorbing state paying reward_floor - absorbing_margin per step for ever (plus alpha *
    # target entropy with the entropy backup), so that failing is never worth more than carrying on
    # (docs/training.md, "Drops").
    reward_floor: float | None = None
    absorbing_margin: float = 1.0
    drq_pad: int = 4  # DrQ random shift (edge padding), 0 disables
    # torch.compile each update step's losses whole in the learner (encoder, actor, target and ensemble,
    # forward and backward; ~30-90 s of compile per process). False: the float32 eager path, the reference
    # numerics.
    compile: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.image_encoder not in IMAGE_ENCODERS:
            raise ValueError(f"image_encoder={self.image_encoder!r}: choose one of {IMAGE_ENCODERS}")
        if not 1 <= self.num_min_qs <= self.num_critics:
            raise ValueError(
                f"num_min_qs={self.num_min_qs} must be in [1, num_critics={self.num_critics}]"
            )
        if self.utd_ratio < 1:
            raise ValueError(f"utd_ratio={self.utd_ratio} must be >= 1")
        if self.reward_floor is not None and not 0.0 <= self.discount < 1.0:
            raise ValueError(
                f"reward_floor needs discount in [0, 1) for a finite drop value; got {self.discount}"
            )
        if self.absorbing_margin <= 0:
            raise ValueError(
                f"absorbing_margin={self.absorbing_margin} must be > 0 (a drop strictly below holding)"
            )
        if self.log_std_min >= self.log_std_max:
            raise ValueError("log_std_min must be < log_std_max")
        self._check_values()

    def _check_values(self) -> None:
        """Every number in range, named with the fix: a bad value fails here, not deep inside an update."""

        def need(ok: bool, name: str, rule: str) -> None:
            if not ok:
                raise ValueError(f"{name}={getattr(self, name)!r} is invalid: it must be {rule}")

        def fin(x) -> bool:
            return isinstance(x, int | float) and math.isfinite(x)

        for name in (
            "batch_size",
            "utd_ratio",
            "num_critics",
            "encoder_latent_dim",
            "drq_channels",
            "spatial_embedding_features",
        ):
            need(getattr(self, name) >= 1, name, ">= 1")
        need(fin(self.discount) and 0.0 < self.discount <= 1.0, "discount", "in (0, 1]")
        need(fin(self.tau) and 0.0 < self.tau <= 1.0, "tau", "in (0, 1] (the target critic's EMA rate)")
        for name in ("actor_lr", "critic_lr", "temperature_lr"):
            need(fin(getattr(self, name)) and getattr(self, name) > 0, name, "> 0 and finite")
        need(fin(self.log_std_min), "log_std_min", "finite, below log_std_max")
        need(fin(self.log_std_max), "log_std_max", "finite, above log_std_min")
        need(self.n_obs_steps >= 1, "n_obs_steps", ">= 1")
        need(fin(self.absorbing_margin), "absorbing_margin", "finite")
        need(self.drq_pad >= 0, "drq_pad", ">= 0 pixels (0 disables DrQ)")
        need(all(int(k) >= 1 for k in self.env_state_yaw_harmonics), "env_state_yaw_harmonics",
             "a list of positive integers (symmetry orders), e.g. [3] for the 3-prong")
        for name in ("actor_hidden_dims", "critic_hidden_dims", "drq_strides"):
            need(len(getattr(self, name)) >= 1 and all(int(d) >= 1 for d in getattr(self, name)), name,
                 "a non-empty list of positive integers")
        if self.init_temperature is not None:
            need(
                fin(self.init_temperature) and self.init_temperature > 0, "init_temperature", "> 0 (or None)"
            )
        if self.target_entropy is not None:
            need(fin(self.target_entropy), "target_entropy", "finite (or None: -|A| / 2)")
        if self.reward_floor is not None:
            need(fin(self.reward_floor), "reward_floor", "finite (or None)")
        for name in ("action_low", "action_high"):
            bound = getattr(self, name)
            if bound is not None:
                need(
                    all(fin(float(x)) for x in bound),
                    name,
                    "finite on every dimension (tanh actions are scaled into [action_low, action_high])",
                )

    # ---- features ------------------------------------------------------------------------------------------
    @property
    def image_keys(self) -> list[str]:
        return sorted(k for k, f in self.input_features.items() if f.type is FeatureType.VISUAL)

    @property
    def vector_keys(self) -> list[str]:
        """State-like inputs, concatenated in this order."""
        return [k for k in (OBS_STATE, OBS_ENV_STATE) if k in self.input_features]

    @property
    def action_dim(self) -> int:
        return int(self.output_features[ACTION].shape[0])

    @property
    def resolved_init_temperature(self) -> float:
        if self.init_temperature is not None:
            return self.init_temperature
        return 0.1 if self.image_keys else 1.0

    @property
    def resolved_target_entropy(self) -> float:
        return self.target_entropy if self.target_entropy is not None else -self.action_dim / 2.0

    def validate_features(self) -> None:
        if ACTION not in self.output_features:
            raise ValueError("output_features needs 'action' (PolicyFeature(type=ACTION, shape=(A,)))")
        if not self.vector_keys and not self.image_keys:
            raise ValueError(
                f"input_features needs '{OBS_STATE}', '{OBS_ENV_STATE}' or '{OBS_IMAGES}.<camera>' keys; "
                f"got {sorted(self.input_features)}"
            )
        for key in self.image_keys:
            if not key.startswith(OBS_IMAGES + "."):
                raise ValueError(f"image feature {key!r} must be named '{OBS_IMAGES}.<camera>'")
        a = self.action_dim
        for name in ("action_low", "action_high"):
            bound = getattr(self, name)
            if bound is not None and len(bound) != a:
                raise ValueError(f"{name} has {len(bound)} values but the action has {a} dimensions")
        if self.action_low is not None and self.action_high is not None:
            if any(lo >= hi for lo, hi in zip(self.action_low, self.action_high)):
                raise ValueError("action_low must be < action_high on every dimension")

    def get_optimizer_preset(self) -> MultiAdamConfig:
        """Only lerobot-train asks (`TrainPipelineConfig.validate`, before any data loads): refuse there, at
        once. The project's learner builds its own optimizers from `actor_lr`, `critic_lr`,
        `temperature_lr`."""
        raise LeRobotTrainRefused()

    def get_scheduler_preset(self) -> None:
        return None

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None
