"""The in-hand RLPD policy the loop trains, and the buffer layout its inputs need.

`--policy.*` gives every RLPD setting except the few the loop fills from the rest of the run (`LOOP_FILLED`);
each one that differs from what `--policy.*` gave is logged with the reason. `build_policy` takes only the
parts of the run's configuration it reads: the policy, learner and reward settings.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.readable import check_pretrained
from reboot_lerobot.hand.constants import JOINT_LOWER, JOINT_UPPER
from reboot_lerobot.hand.features import NUM_JOINTS, STATE_DIM
from reboot_lerobot.learner.policy_config import plain_rlpd_config
from reboot_lerobot.loop.config import LearnerConfig

logger = logging.getLogger(__name__)

ENV_STATE_DIM = len(S.ENV_STATE_NAMES)

# The policy fields the loop fills, whatever `--policy.*` says, and why.
LOOP_FILLED = {
    "backup_entropy": "RLPD/SERL back up no entropy with classifier rewards: true unless reward.type=vice",
    "reward_floor": "the reward source's floor, under which a drop is valued (None on the actor, which acts)",
    "push_to_hub": "the loop saves checkpoints; it never pushes",
}
# What a policy fine-tuned from another run takes from this run's `--policy.*` (its networks stay as they
# were).
RUN_SETTINGS = ("device", "utd_ratio", "batch_size", "discount")


def loop_filled(reward_type: str, reward_floor: float | None) -> dict:
    """The values of `LOOP_FILLED` for this run."""
    return dict(backup_entropy=reward_type != "vice", reward_floor=reward_floor, push_to_hub=False)


def log_overrides(given: RLPDConfig, used: dict) -> None:
    """One INFO line per `--policy.*` value the loop replaced: field, given value, value used, why."""
    for name, value in used.items():
        if getattr(given, name) != value:
            logger.info("policy.%s: given %r, the loop uses %r (%s)", name, getattr(given, name), value,
                        LOOP_FILLED[name])


def policy_input_features(learner: LearnerConfig, image_size: int) -> dict[str, PolicyFeature]:
    feats = {S.STATE: PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,))}
    if learner.use_object_state:
        feats[S.ENV_STATE] = PolicyFeature(type=FeatureType.ENV, shape=(ENV_STATE_DIM,))
    if learner.use_images:
        for cam in learner.cameras:
            shape = (3, image_size, image_size)
            feats[S.image_key(cam)] = PolicyFeature(type=FeatureType.VISUAL, shape=shape)
    return feats


def frame_spec(keys: list[str], image_size: int) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Shape and dtype of each buffered key (images CHW uint8, vectors float32)."""
    sizes = {S.STATE: (STATE_DIM,), S.ENV_STATE: (ENV_STATE_DIM,)}
    return {k: ((3, image_size, image_size), np.dtype(np.uint8)) if k.startswith(S.IMAGE_PREFIX)
            else (sizes[k], np.dtype(np.float32)) for k in keys}


def log_kept_settings(given: RLPDConfig, kept: RLPDConfig) -> list[str]:
    """One INFO line per `--policy.*` value a fine-tuned policy does not take (given, so not the config's
    default, and unlike the checkpoint's): outside `RUN_SETTINGS` the checkpoint's value stays. Returns the
    field names."""
    default = type(given)()
    skip = set(RUN_SETTINGS) | set(LOOP_FILLED) | {"input_features", "output_features", "action_low",
                                                   "action_high"}
    names = []
    for f in dataclasses.fields(given):
        if f.name in skip or not hasattr(kept, f.name):
            continue
        value = getattr(given, f.name)
        if value != getattr(default, f.name) and value != getattr(kept, f.name):
            names.append(f.name)
            logger.info("policy.%s: given %r, the fine-tuned policy keeps its checkpoint's %r (only %s are "
                        "taken from this run)", f.name, value, getattr(kept, f.name), ", ".join(RUN_SETTINGS))
    return names


def action_bounds(learner: LearnerConfig) -> tuple[np.ndarray, np.ndarray]:
    """The policy's action range: the joints' limits, or +-joint_step_rad offsets under relative control."""
    if learner.joint_step_rad is None:
        return JOINT_LOWER, JOINT_UPPER
    step = np.full(NUM_JOINTS, float(learner.joint_step_rad))
    return -step, step


def build_policy(policy: RLPDConfig, learner: LearnerConfig, reward_type: str, image_size: int,
                 reward_floor: float | None = None) -> RLPDPolicy:
    """The in-hand RLPD policy over the 16 finger joints (the wrist holds still in the in-hand phase).

    `policy` (`--policy.*`) gives every RLPD setting; the loop fills the features (from `learner` and
    `image_size`), the joint bounds and `LOOP_FILLED` (from `reward_type` and `reward_floor`). A policy
    fine-tuned from another run (`learner.fine_tune_from`) keeps its networks and takes this run's
    `RUN_SETTINGS` (its compile / bf16 options, fixed when its networks were built, stay as they were)."""
    lc = learner
    filled = loop_filled(reward_type, reward_floor)
    log_overrides(policy, filled)
    low, high = action_bounds(lc)
    if lc.fine_tune_from:
        check_pretrained(lc.fine_tune_from, "pass another checkpoint's policy folder, or restore this one")
        tuned = RLPDPolicy.from_pretrained(lc.fine_tune_from)
        expected = set(policy_input_features(lc, image_size))
        if set(tuned.config.input_features) != expected:
            raise ValueError(f"learner.fine_tune_from={lc.fine_tune_from} takes inputs "
                             f"{sorted(tuned.config.input_features)}, this run feeds {sorted(expected)}")
        if not (np.allclose(tuned.config.action_low, low) and np.allclose(tuned.config.action_high, high)):
            raise ValueError(
                f"learner.fine_tune_from={lc.fine_tune_from} acts in [{tuned.config.action_low[0]:.2f}, "
                f"{tuned.config.action_high[0]:.2f}], ... ; this run's actions are in [{low[0]:.2f}, "
                f"{high[0]:.2f}], ... (set --learner.joint_step_rad as that run had it)"
            )
        log_kept_settings(policy, tuned.config)
        # replace() re-runs the config's checks; the networks' shape fields are untouched
        run = {name: getattr(policy, name) for name in RUN_SETTINGS}
        tuned.config = dataclasses.replace(tuned.config, **run, **filled)
        return tuned.to(policy.device)
    pcfg = plain_rlpd_config(
        policy,
        input_features=policy_input_features(lc, image_size),
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(NUM_JOINTS,))},
        action_low=[float(x) for x in low],
        action_high=[float(x) for x in high],
        **filled,
    )
    return RLPDPolicy(pcfg)


def policy_compiles(cfg) -> bool:
    """Whether the learner this run builds is compiled: a fine-tuned policy keeps its checkpoint's `compile`
    (not in `RUN_SETTINGS`), so the machine tuning (inductor's pinned thread count) must read it there."""
    import json
    from pathlib import Path

    source = getattr(getattr(cfg, "learner", None), "fine_tune_from", None)
    config = Path(source) / "config.json" if source else None
    if config is not None and config.is_file():
        return bool(json.loads(config.read_text()).get("compile", False))
    return bool(cfg.policy.compile)
