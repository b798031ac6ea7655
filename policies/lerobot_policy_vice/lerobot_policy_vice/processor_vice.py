"""Pre/post-processors for VICE: images need no dataset statistics (the model scales uint8 and applies the
ImageNet normalisation itself), so the pipelines only move tensors between devices."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import (
    DeviceProcessorStep,
    IdentityProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    policy_action_to_transition,
    transition_to_policy_action,
)

from .configuration_vice import ViceConfig


def make_vice_pre_post_processors(
    config: ViceConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    pre = PolicyProcessorPipeline(
        steps=[DeviceProcessorStep(device=config.device)], name="policy_preprocessor"
    )
    post = PolicyProcessorPipeline(
        steps=[DeviceProcessorStep(device="cpu"), IdentityProcessorStep()],
        name="policy_postprocessor",
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    return pre, post
