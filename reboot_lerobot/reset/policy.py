"""A trained reset policy (any LeRobot checkpoint: ACT, or a plugin) driving the hand from robot
observations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from reboot_lerobot.data import schemas as S
from reboot_lerobot.hand.features import CAMERAS, action_dict, state_vector


def resolve_checkpoint(path: str | Path) -> Path:
    """Accept a `pretrained_model` dir, a checkpoint dir, or a lerobot-train output dir (uses its last
    checkpoint)."""
    p = Path(path)
    from reboot_lerobot.data.readable import check_pretrained

    for cand in (p, p / "pretrained_model", p / "checkpoints" / "last" / "pretrained_model"):
        if (cand / "config.json").is_file() and (cand / "model.safetensors").is_file():
            check_pretrained(cand, "retrain it with reboot-train-reset, or restore it from a copy")
            return cand
    raise FileNotFoundError(
        f"no LeRobot policy checkpoint under {p} (looked for config.json + model.safetensors "
        "in it, in pretrained_model/ and in checkpoints/last/pretrained_model/); "
        "train one with reboot-train-reset"
    )


class LeRobotResetPolicy:
    """Wraps a LeRobot policy and its saved pre/post-processors into the ResetRunner's `reset()` / `act()`."""

    def __init__(self, path: str | Path, device: str = "cpu"):
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors
        from lerobot.utils.import_utils import register_third_party_plugins

        register_third_party_plugins()  # plugin policy types (resetbc) register on import

        self.path = resolve_checkpoint(path)
        cfg = PreTrainedConfig.from_pretrained(self.path)
        cfg.device = device
        self.config = cfg
        self.device = torch.device(device)
        self.policy = get_policy_class(cfg.type).from_pretrained(self.path, config=cfg)
        self.policy.to(self.device).eval()
        self.pre, self.post = make_pre_post_processors(
            cfg, pretrained_path=str(self.path),
            preprocessor_overrides={"device_processor": {"device": device}},
            postprocessor_overrides={"device_processor": {"device": "cpu"}},
        )
        self.cameras = tuple(c for c in CAMERAS if S.image_key(c) in cfg.input_features)

    def reset(self) -> None:
        self.policy.reset()

    def batch(self, observation: dict) -> dict:
        b: dict = {S.STATE: torch.from_numpy(state_vector(observation)).unsqueeze(0).to(self.device)}
        for cam in self.cameras:
            img = torch.from_numpy(np.ascontiguousarray(observation[cam])).permute(2, 0, 1).float() / 255.0
            b[S.image_key(cam)] = img.unsqueeze(0).to(self.device)
        return b

    @torch.no_grad()
    def act(self, observation: dict) -> dict[str, float]:
        action = self.post(self.policy.select_action(self.pre(self.batch(observation))))
        return action_dict(action.squeeze(0).cpu().numpy())


def load_reset_policy(path: str | Path, device: str = "cpu") -> LeRobotResetPolicy:
    return LeRobotResetPolicy(path, device=device)
