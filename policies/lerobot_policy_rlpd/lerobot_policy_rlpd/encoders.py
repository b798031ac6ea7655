"""Observation encoders: cameras through one shared conv trunk, then Dense + LayerNorm + tanh, plus raw state.

Two trunks: RLPD/DrQ's small conv stack (`drq`, the CPU default) and torchvision's MobileNetV3-Small with a
learned spatial embedding per camera (`mobilenet_v3_small`, the paper's encoder). Images may be uint8 (scaled
by 1/255 here) or float in [0, 1], channels first.
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch
from lerobot.utils.constants import OBS_ENV_STATE
from torch import Tensor, nn

from .configuration_rlpd import RLPDConfig

logger = logging.getLogger(__name__)

_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


def to_float_image(x: Tensor) -> Tensor:
    return x.float().div_(255.0) if x.dtype == torch.uint8 else x.float()


class DrQTrunk(nn.Module):
    """3x3 convs with ReLU (RLPD's D4PG-style encoder); the output is flattened."""

    def __init__(self, in_channels: int, channels: int, strides: list[int]):
        super().__init__()
        layers: list[nn.Module] = []
        for i, s in enumerate(strides):
            layers += [
                nn.Conv2d(in_channels if i == 0 else channels, channels, 3, stride=s),
                nn.ReLU(inplace=True),
            ]
        self.net = nn.Sequential(*layers)
        for m in self.net:
            if isinstance(m, nn.Conv2d):  # RLPD's default_init (Xavier-uniform), zero biases
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


class SpatialLearnedEmbeddings(nn.Module):
    """SERL's learned spatial pooling: (B, C, H, W) -> (B, C * F), F learned maps weighted over H x W."""

    def __init__(self, channels: int, height: int, width: int, num_features: int):
        super().__init__()
        self.kernel = nn.Parameter(torch.empty(channels, height, width, num_features))
        nn.init.kaiming_normal_(self.kernel, mode="fan_in")

    def forward(self, x: Tensor) -> Tensor:
        return torch.einsum("bchw,chwf->bcf", x, self.kernel).flatten(1)


def _load_mobilenet_weights(features: nn.Module, source: str) -> None:
    """Load ImageNet (or any) MobileNetV3-Small weights from a local file or `hf://<repo_id>/<filename>`."""
    if source.startswith("hf://"):
        from huggingface_hub import hf_hub_download

        repo_id, _, filename = source[len("hf://") :].rpartition("/")
        if not repo_id:
            raise ValueError(f"pretrained_encoder_weights={source!r}: use 'hf://<owner>/<repo>/<filename>'")
        try:
            path = Path(hf_hub_download(repo_id=repo_id, filename=filename))
        except Exception as e:  # offline or missing: say what to do instead
            raise RuntimeError(
                f"could not fetch MobileNetV3 weights {source!r} ({type(e).__name__}: {e}); pass a local "
                "file "
                "with --policy.pretrained_encoder_weights=/path/mobilenet_v3_small.pth or leave it unset "
                "for random initialisation"
            ) from e
    else:
        path = Path(source)
        if not path.is_file():
            raise FileNotFoundError(f"pretrained_encoder_weights={source!r}: no such file")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        state = load_file(str(path))
    else:
        state = torch.load(path, map_location="cpu", weights_only=True)
    state = {k.removeprefix("features."): v for k, v in state.items() if not k.startswith("classifier.")}
    features.load_state_dict(state, strict=True)
    logger.info("MobileNetV3-Small encoder weights loaded from %s", source)


class MobileNetTrunk(nn.Module):
    """torchvision MobileNetV3-Small feature extractor (576 channels, stride 32), ImageNet input
    normalisation.

    BatchNorm layers always run on their stored statistics (eval mode) while their affine weights still train:
    RL batches mix prior and online data and the target copy is an EMA of parameters only, so batch statistics
    would make online and target encoders disagree.
    """

    def __init__(self, weights: str | None, freeze: bool):
        super().__init__()
        from torchvision.models import mobilenet_v3_small

        self.features = mobilenet_v3_small(weights=None).features
        if weights:
            _load_mobilenet_weights(self.features, weights)
        else:
            logger.warning(
                "MobileNetV3-Small encoder is randomly initialised (no pretrained_encoder_weights given; "
                "ImageNet weights cannot be downloaded offline)"
            )
        if freeze:
            self.features.requires_grad_(False)
        self.register_buffer("mean", torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def train(self, mode: bool = True) -> MobileNetTrunk:
        super().train(mode)
        for m in self.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.eval()
        return self

    def forward(self, x: Tensor) -> Tensor:
        return self.features((x - self.mean) / self.std)


class ObservationEncoder(nn.Module):
    """dict of observations -> (B, D) features: [tanh(LN(Dense(camera features))), state,
    environment_state]."""

    def __init__(self, config: RLPDConfig):
        super().__init__()
        self.image_keys = config.image_keys
        self.vector_keys = config.vector_keys
        self.vector_dim = sum(int(config.input_features[k].shape[0]) for k in self.vector_keys)
        self.yaw_harmonics = [int(k) for k in config.env_state_yaw_harmonics]
        if self.yaw_harmonics:
            if OBS_ENV_STATE not in self.vector_keys or config.input_features[OBS_ENV_STATE].shape[0] < 7:
                raise ValueError(
                    f"env_state_yaw_harmonics={self.yaw_harmonics} reads the object quaternion at "
                    f"{OBS_ENV_STATE}[3:7]: add that feature (7+ numbers) or leave the harmonics empty"
                )
            self.vector_dim += 2 * len(self.yaw_harmonics)
        self.latent_dim = config.encoder_latent_dim if self.image_keys else 0
        self.trunk: nn.Module | None = None
        self.bf16 = config.bf16_matmul  # conv trunk in bfloat16 autocast; projection and LayerNorm in float32
        if not self.image_keys:
            return
        shapes = {tuple(config.input_features[k].shape) for k in self.image_keys}
        if len(shapes) != 1:
            raise ValueError(
                f"all cameras must share one (C, H, W) shape for the shared encoder; got {shapes}"
            )
        c, h, w = shapes.pop()
        if config.image_encoder == "drq":
            self.trunk = DrQTrunk(c, config.drq_channels, config.drq_strides)
        else:
            self.trunk = MobileNetTrunk(
                config.pretrained_encoder_weights, config.freeze_pretrained_encoder
            ).train()
        try:
            with torch.no_grad():
                fc, fh, fw = self.trunk(torch.zeros(1, c, h, w)).shape[1:]
        except RuntimeError as e:
            raise ValueError(
                f"{h}x{w} images are too small for the {config.image_encoder} encoder (drq_strides="
                f"{config.drq_strides}); use larger images or smaller strides, e.g. "
                "--policy.drq_strides=[2,1,1,1]"
            ) from e
        if config.image_encoder == "mobilenet_v3_small":
            self.pools = nn.ModuleList(
                SpatialLearnedEmbeddings(fc, fh, fw, config.spatial_embedding_features)
                for _ in self.image_keys
            )
            per_camera = fc * config.spatial_embedding_features
        else:
            self.pools = None
            per_camera = fc * fh * fw
        self.project = nn.Linear(per_camera * len(self.image_keys), config.encoder_latent_dim)
        nn.init.xavier_uniform_(self.project.weight)
        nn.init.zeros_(self.project.bias)
        self.norm = nn.LayerNorm(config.encoder_latent_dim)

    @property
    def output_dim(self) -> int:
        return self.latent_dim + self.vector_dim

    def forward(self, obs: dict[str, Tensor]) -> Tensor:
        parts: list[Tensor] = []
        if self.trunk is not None:
            n = len(self.image_keys)
            images = [to_float_image(obs[k]) for k in self.image_keys]
            images = images[0] if n == 1 else torch.cat(images, dim=0)  # all cameras in one trunk pass
            with torch.autocast(images.device.type, dtype=torch.bfloat16, enabled=self.bf16):
                maps = self.trunk(images).float().chunk(n, dim=0)
            if self.pools is not None:
                feats = [pool(m) for pool, m in zip(self.pools, maps)]
            else:
                feats = [m.flatten(1) for m in maps]
            parts.append(torch.tanh(self.norm(self.project(torch.cat(feats, dim=-1)))))
        parts += [obs[k].float() for k in self.vector_keys]
        if self.yaw_harmonics:
            parts.append(yaw_harmonics(obs[OBS_ENV_STATE].float()[..., 3:7], self.yaw_harmonics))
        return parts[0] if len(parts) == 1 else torch.cat(parts, dim=-1)


def yaw_harmonics(quat_wxyz: Tensor, orders: list[int]) -> Tensor:
    """[sin(k yaw), cos(k yaw) for k in orders] of each quaternion's heading about world z, (..., 2 len)."""
    w, x, y, z = quat_wxyz.unbind(-1)
    yaw = torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return torch.cat([torch.stack((torch.sin(k * yaw), torch.cos(k * yaw)), dim=-1) for k in orders], dim=-1)


def random_shift(images: Tensor, pad: int, generator: torch.Generator | None = None) -> Tensor:
    """DrQ augmentation: shift each image by up to `pad` pixels with edge (replicate) padding, on uint8 or
    float.

    Equivalent to padding by `pad` and random-cropping back to (H, W), done as one `gather` with clamped
    indices.
    """
    if pad <= 0:
        return images
    b, c, h, w = images.shape
    dev = images.device
    gen_dev = generator.device if generator is not None else dev
    shifts = torch.randint(0, 2 * pad + 1, (2, b), generator=generator, device=gen_dev).to(dev) - pad
    rows = (torch.arange(h, device=dev).unsqueeze(0) + shifts[0].unsqueeze(1)).clamp_(0, h - 1)
    cols = (torch.arange(w, device=dev).unsqueeze(0) + shifts[1].unsqueeze(1)).clamp_(0, w - 1)
    flat = (rows.unsqueeze(2) * w + cols.unsqueeze(1)).view(b, 1, h * w).expand(b, c, h * w)
    return torch.gather(images.reshape(b, c, h * w), 2, flat).view(b, c, h, w)


__all__ = ["ObservationEncoder", "random_shift", "to_float_image"]
