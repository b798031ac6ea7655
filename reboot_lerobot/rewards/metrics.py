"""Held-out separation of goal and non-goal frames: accuracy at p = 0.5 and ROC-AUC of the logits."""

from __future__ import annotations

import numpy as np
from sklearn.metrics import roc_auc_score


def separation_metrics(goal_logits: np.ndarray, non_goal_logits: np.ndarray) -> dict[str, float]:
    goal_logits = np.asarray(goal_logits, dtype=np.float64).reshape(-1)
    non_goal_logits = np.asarray(non_goal_logits, dtype=np.float64).reshape(-1)
    if goal_logits.size == 0 or non_goal_logits.size == 0:
        raise ValueError(
            f"evaluation needs goal and non-goal frames; got {goal_logits.size} and {non_goal_logits.size}."
        )
    scores = np.concatenate([goal_logits, non_goal_logits])
    labels = np.concatenate([np.ones(goal_logits.size), np.zeros(non_goal_logits.size)])
    correct = np.concatenate([goal_logits >= 0.0, non_goal_logits < 0.0])
    return {
        "accuracy": float(correct.mean()),
        "balanced_accuracy": float(
            0.5 * (correct[: goal_logits.size].mean() + correct[goal_logits.size :].mean())
        ),
        "roc_auc": float(roc_auc_score(labels, scores)),
        "goal_prob_mean": float((1.0 / (1.0 + np.exp(-goal_logits))).mean()),
        "non_goal_prob_mean": float((1.0 / (1.0 + np.exp(-non_goal_logits))).mean()),
        "n_goal": int(goal_logits.size),
        "n_non_goal": int(non_goal_logits.size),
    }
