"""The dataset layer: every artifact that crosses a stage is a LeRobot v3.0 dataset (docs/datasets.md).
Layer 4: may import hand, tasks, sim and teleop (docs/interfaces.md, "Layers").

Names load lazily so ``import reboot_lerobot.data.schemas`` does not pull in LeRobot's dataset stack.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "RewardSource": "schemas", "reset_demo_features": "schemas", "goal_features": "schemas",
    "replay_features": "schemas",
    "EpisodeWriter": "writer", "ReplayWriter": "writer",
    "repair_dataset": "repair",
    "PriorSource": "prior", "PriorSpec": "prior", "PriorData": "prior", "load_prior": "prior",
    "load_frames": "reader", "read_frames": "reader", "read_columns": "reader", "resolve_root": "reader",
    "DatasetSource": "reader",
    "freeze_rewards": "freeze", "checkpoint_sha256": "freeze",
    "GoalProcedure": "goals", "collect_goals": "goals",
    "write_card": "cards", "push_dataset": "hub",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value
    return value
