"""VICE rewards: the goal-image classifier's training (`ViceTrainer`) and frozen inference (`load_vice`).
Layer 5 (beside reset, which it does not import): may import hand, tasks, sim, teleop and data."""

from .inference import ViceReward, load_reward_fn, load_vice
from .metrics import separation_metrics
from .trainer import ViceTrainer

__all__ = ["ViceReward", "ViceTrainer", "load_reward_fn", "load_vice", "separation_metrics"]
