"""VICE goal classifier: MobileNetV3-Small per camera + learned spatial embedding + dropout MLP head.

The reward is log p(goal | o) = log sigmoid(D(o)). Training follows eq. (2) of the REBOOT paper, with mixup
and the gradient penalty taken on the concatenated camera embeddings (see `forward`): torchvision's hardswish
has no double backward, and the penalty on the embedding is what SERL's VICE does.
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch
import torch.nn.functional as F
import torchvision
from huggingface_hub.constants import SAFETENSORS_SINGLE_FILE
from lerobot.rewards.pretrained import PreTrainedRewardModel
from safetensors.torch import save_file
from torch import Tensor, nn

from .augment import random_shift
from .configuration_vice import IMAGE_KEY_PREFIX, LOGIT_KEY, ViceConfig
from .legacy import load_config
from .losses import gradient_penalty, mixup, mixup_bce, sample_mixup, smooth_labels

logger = logging.getLogger(__name__)

# Batch key of the 0/1 goal labels that `forward` trains on (ViceTrainer sets it: goals 1, replay 0).
LABEL_KEY = "vice.label"
HUB_PREFIX = "hf://"
_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


class SpatialLearnedEmbedding(nn.Module):
    """Learned per-location kernels over a (C, H, W) feature map -> a (C * F) vector.

    Unlike global average pooling it keeps *where* things are, which is what an object's pose is about.
    out[b, c, f] = sum_{h, w} x[b, c, h, w] * kernel[c, h, w, f].
    """

    def __init__(self, channels: int, height: int, width: int, num_features: int = 8):
        super().__init__()
        self.kernel = nn.Parameter(torch.empty(channels, height, width, num_features))
        # Unit-variance outputs for unit-variance inputs: each output sums H * W products.
        nn.init.normal_(self.kernel, std=(height * width) ** -0.5)

    @property
    def out_dim(self) -> int:
        c, _, _, f = self.kernel.shape
        return c * f

    def forward(self, features: Tensor) -> Tensor:
        if tuple(features.shape[1:]) != tuple(self.kernel.shape[:3]):
            raise ValueError(
                f"feature map {tuple(features.shape[1:])} does not match the spatial embedding "
                f"{tuple(self.kernel.shape[:3])}: the image size differs from the one this classifier was "
                "built for"
            )
        return torch.einsum("bchw,chwf->bcf", features, self.kernel).flatten(1)


def _mobilenet_features(width_mult: float, bn_momentum: float) -> nn.Module:
    features = torchvision.models.mobilenet_v3_small(weights=None, width_mult=width_mult).features
    for module in features.modules():
        if isinstance(module, nn.BatchNorm2d):
            module.momentum = bn_momentum
    return features


def _module_name(key: str) -> str:
    return key.removeprefix(IMAGE_KEY_PREFIX).replace(".", "_")


def hub_offline() -> bool:
    """HF_HUB_OFFLINE as huggingface_hub itself reads it (once, at its import): the toolkit's one reading."""
    from huggingface_hub import constants

    return constants.is_offline_mode()


def _resolve_weights_file(spec: str) -> Path:
    """A local state-dict path, or `hf://<repo_id>/<filename>` downloaded with huggingface_hub."""
    if not spec.startswith(HUB_PREFIX):
        path = Path(spec).expanduser()
        if not path.is_file():
            raise FileNotFoundError(
                f"ViceConfig.pretrained_weights={spec!r} is not a file. Give a torchvision MobileNetV3-Small "
                f"state dict (.pth/.safetensors) or '{HUB_PREFIX}<repo_id>/<filename>'."
            )
        return path
    parts = spec.removeprefix(HUB_PREFIX).split("/")
    if len(parts) < 3:
        raise ValueError(
            f"ViceConfig.pretrained_weights={spec!r}: expected '{HUB_PREFIX}<owner>/<repo>/<filename>'."
        )
    from huggingface_hub import hf_hub_download

    if hub_offline():
        raise RuntimeError(
            f"ViceConfig.pretrained_weights={spec!r} needs the Hub but HF_HUB_OFFLINE is set: download the "
            "file "
            "on a connected machine and pass its local path, or set pretrained_weights=None for random init."
        )
    return Path(hf_hub_download(repo_id="/".join(parts[:2]), filename="/".join(parts[2:])))


def load_mobilenet_state_dict(spec: str) -> dict[str, Tensor]:
    """The `features.*` part of a torchvision MobileNetV3-Small state dict, with the prefix stripped."""
    path = _resolve_weights_file(spec)
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        state = load_file(str(path))
    else:
        state = torch.load(str(path), map_location="cpu", weights_only=True)
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if any(k.startswith("features.") for k in state):
        state = {k.removeprefix("features."): v for k, v in state.items() if k.startswith("features.")}
    return state


class ViceRewardModel(PreTrainedRewardModel):
    """Goal classifier as a LeRobot reward model (`make_reward_model`, `save_pretrained`, `from_pretrained`,
    `push_to_hub`); `compute_reward` is the paper's reward log p(goal | o).

    Observation batches: `observation.images.<camera>` as uint8 (scaled by 1/255 here) or float [0, 1], (N, 3,
    H, W).
    """

    config_class = ViceConfig
    name = "vice"

    def __init__(self, config: ViceConfig, load_pretrained_weights: bool = True, **kwargs):
        super().__init__(config)  # LeRobot's factory passes dataset_stats / dataset_meta; VICE needs neither
        config.validate_features()
        self.config: ViceConfig = config
        self.image_keys = config.image_keys
        names = [_module_name(k) for k in self.image_keys]
        if config.shared_encoder:
            shared = _mobilenet_features(config.width_mult, config.bn_momentum)
            self.encoders = nn.ModuleDict({"shared": shared})
        else:
            self.encoders = nn.ModuleDict(
                {n: _mobilenet_features(config.width_mult, config.bn_momentum) for n in names}
            )
        if load_pretrained_weights:
            self._init_encoder_weights()
        # NHWC convolutions run 1.5-3x faster than NCHW on CPU here (oneDNN), training and inference alike.
        self.encoders.to(memory_format=torch.channels_last)
        embeddings = {}
        for key, n in zip(self.image_keys, names, strict=True):
            _, h, w = config.input_features[key].shape
            c, fh, fw = self._feature_shape(self._encoder(n), h, w)
            embeddings[n] = SpatialLearnedEmbedding(c, fh, fw, config.spatial_features)
        self.spatial = nn.ModuleDict(embeddings)
        self.embedding_dim = sum(e.out_dim for e in self.spatial.values())
        self.head = nn.Sequential(
            nn.Dropout(config.embedding_dropout),
            nn.Linear(self.embedding_dim, config.hidden_dim),
            nn.LeakyReLU(),
            nn.Dropout(config.head_dropout),
            nn.Linear(config.hidden_dim, 1),
        )
        self.register_buffer("_mean", torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("_std", torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        if config.freeze_encoder:
            self.encoders.requires_grad_(False)
            self.encoders.eval()

    @classmethod
    def from_pretrained(
        cls, pretrained_name_or_path: str | Path, *, config: ViceConfig | None = None, **kwargs
    ):
        """Load a checkpoint, also one saved while VICE was a policy (`legacy.py`); the ImageNet init is
        skipped (the checkpoint holds the trained encoder)."""
        hub_keys = (
            "force_download",
            "resume_download",
            "proxies",
            "token",
            "cache_dir",
            "local_files_only",
            "revision",
        )
        if config is None:
            config = load_config(pretrained_name_or_path, **{k: kwargs[k] for k in hub_keys if k in kwargs})
        if not isinstance(config, ViceConfig):
            raise ValueError(
                f"{pretrained_name_or_path}: config is a {type(config).__name__}, not a ViceConfig."
            )
        kwargs.setdefault("strict", True)
        return super().from_pretrained(
            pretrained_name_or_path, config=config, load_pretrained_weights=False, **kwargs
        )

    def push_to_hub(self, repo_id: str, **kwargs) -> str:
        """Upload config.json + model.safetensors like any LeRobot model; offline, fail before any network
        call."""
        if hub_offline():
            raise RuntimeError(
                f"cannot push the VICE classifier to '{repo_id}': HF_HUB_OFFLINE is set. Save it with "
                f"save_pretrained(dir) and upload that folder later (`hf upload {repo_id} <dir>`)."
            )
        return super().push_to_hub(repo_id, **kwargs)

    def _save_pretrained(self, save_directory: Path) -> None:
        # safetensors stores contiguous tensors only; the encoders' weights are channels-last in memory.
        self.config._save_pretrained(save_directory)
        state_dict = {k: v.contiguous() for k, v in self.state_dict().items()}
        save_file(state_dict, str(Path(save_directory) / SAFETENSORS_SINGLE_FILE), metadata={"format": "pt"})

    # ---------------------------------------------------------------- building blocks

    def _encoder(self, name: str) -> nn.Module:
        return self.encoders["shared"] if self.config.shared_encoder else self.encoders[name]

    @staticmethod
    @torch.no_grad()
    def _feature_shape(encoder: nn.Module, height: int, width: int) -> tuple[int, int, int]:
        was_training = encoder.training
        encoder.eval()
        out = encoder(torch.zeros(1, 3, height, width))
        encoder.train(was_training)
        return tuple(out.shape[1:])

    def _init_encoder_weights(self) -> None:
        spec = self.config.pretrained_weights
        if spec is None:
            logger.info("VICE encoder: random initialisation (ViceConfig.pretrained_weights is None).")
            return
        state = load_mobilenet_state_dict(spec)
        for name, encoder in self.encoders.items():
            try:
                encoder.load_state_dict(state, strict=True)
            except RuntimeError as err:
                raise ValueError(
                    f"ViceConfig.pretrained_weights={spec!r} does not fit MobileNetV3-Small features with "
                    f"width_mult={self.config.width_mult}: {err}"
                ) from err
            logger.info("VICE encoder %s: ImageNet weights loaded from %s", name, spec)

    def _warm_up_batch_norm(self) -> None:
        """Average the BatchNorm statistics exactly over the first batches, then track with `bn_momentum`.

        With a fixed small momentum the eval-mode statistics stay close to their initial values for tens of
        steps, which flattens the eval-mode logits of a freshly initialised classifier to a constant.
        """
        for module in self.encoders.modules():
            if isinstance(module, nn.BatchNorm2d) and module.training:
                seen = int(module.num_batches_tracked)
                module.momentum = max(self.config.bn_momentum, 1.0 / (seen + 1))

    def train(self, mode: bool = True) -> ViceRewardModel:
        super().train(mode)
        if self.config.freeze_encoder:
            self.encoders.eval()
        return self

    def _prepare(self, key: str, images: Tensor) -> Tensor:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(
                f"batch[{key!r}] has shape {tuple(images.shape)}: expected (N, 3, H, W), channels first."
            )
        expected = tuple(self.config.input_features[key].shape[1:])
        if tuple(images.shape[2:]) != expected:
            raise ValueError(
                f"batch[{key!r}] is {tuple(images.shape[2:])} px but this classifier was built for "
                f"{expected}: "
                "resize the images or build a classifier with that image_size."
            )
        device = self._mean.device
        if images.dtype == torch.uint8:
            return images.to(device).float().div_(255.0)
        return images.to(device=device, dtype=torch.float32)

    def embed(
        self, batch: dict[str, Tensor], augment: bool = False, generator: torch.Generator | None = None
    ) -> Tensor:
        """Concatenated per-camera spatial embeddings, (N, embedding_dim)."""
        missing = [k for k in self.image_keys if k not in batch]
        if missing:
            raise KeyError(f"VICE batch lacks {missing}; it has {sorted(batch)}.")
        parts = []
        for key in self.image_keys:
            name = _module_name(key)
            x = self._prepare(key, batch[key])
            if augment:
                x = random_shift(x, self.config.augmentation_pad, generator)
            x = ((x - self._mean) / self._std).contiguous(memory_format=torch.channels_last)
            parts.append(self.spatial[name](self._encoder(name)(x)))
        return torch.cat(parts, dim=1)

    def logits(self, batch: dict[str, Tensor]) -> Tensor:
        return self.head(self.embed(batch)).squeeze(-1)

    # ---------------------------------------------------------------- training

    def forward(
        self,
        batch: dict[str, Tensor],
        lam: float | None = None,
        perm: Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, dict]:
        """Eq. (2) on a labelled batch (`batch["vice.label"]` 1 for goals, 0 for replay).

        DrQ shift of every image, embedding, mixup of embeddings and of the smoothed targets, mixed BCE, and
        the gradient penalty of the head's logit with respect to the mixed embedding. `lam` and `perm` fix the
        mixup (tests); otherwise they are drawn from Beta(alpha, alpha) and a random permutation with
        `generator`.
        """
        if LABEL_KEY not in batch:
            raise KeyError(f"VICE training batch needs {LABEL_KEY!r} (1 = goal, 0 = replay).")
        if self.training:
            self._warm_up_batch_norm()
        emb = self.embed(batch, augment=self.training, generator=generator)
        labels = torch.as_tensor(batch[LABEL_KEY], device=emb.device, dtype=emb.dtype).reshape(-1)
        if labels.shape[0] != emb.shape[0]:
            raise ValueError(f"{LABEL_KEY} has {labels.shape[0]} entries for {emb.shape[0]} observations.")
        if lam is None or perm is None:
            lam, perm = sample_mixup(emb.shape[0], self.config.mixup_alpha, generator, emb.device)
        perm = perm.to(emb.device)
        targets = smooth_labels(labels, self.config.label_smoothing)
        mixed = mixup(emb, lam, perm)
        penalty, logits = gradient_penalty(self.head, mixed)
        logits = logits.squeeze(-1)
        bce = mixup_bce(logits, targets, lam, perm)
        loss = bce + self.config.gradient_penalty_weight * penalty
        with torch.no_grad():
            is_goal = labels > 0.5
            info = {
                "loss": loss.item(),
                "bce": bce.item(),
                "gradient_penalty": penalty.item(),
                "mixup_lambda": float(lam),
                "logit_goal": logits[is_goal].mean().item() if is_goal.any() else float("nan"),
                "logit_replay": logits[~is_goal].mean().item() if (~is_goal).any() else float("nan"),
            }
        return loss, info

    def get_optim_params(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    # ---------------------------------------------------------------- inference

    @torch.no_grad()
    def goal_log_prob(self, batch: dict[str, Tensor]) -> Tensor:
        """log p(goal | o) = log sigmoid(logit), (N,); numerically stable for any logit."""
        return F.logsigmoid(self.logits(batch))

    def compute_reward(self, batch: dict[str, Tensor]) -> Tensor:
        """The REBOOT reward of each observation, log p(goal | o), shaped (N,) (LeRobot's reward-model
        API)."""
        return self.goal_log_prob(batch)


__all__ = [
    "LABEL_KEY",
    "LOGIT_KEY",
    "SpatialLearnedEmbedding",
    "ViceRewardModel",
    "load_mobilenet_state_dict",
]
