"""Pre/post processors for `rlpd`: rename, batch, device (no normalisation: RLPD scales actions to the bounds
inside the policy and reads raw state and uint8 images)."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from .configuration_rlpd import RLPDConfig


def make_rlpd_pre_post_processors(
    config: RLPDConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """LeRobot's default pipelines; `normalization_mapping` is IDENTITY for every feature type by default."""
    return make_default_pre_post_processors(config, dataset_stats)
