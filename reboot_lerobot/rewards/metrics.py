"""Held-out separation of goal and non-goal frames: accuracy at p = 0.5 and ROC-AUC of the logits."""

from __future__ import annotations

import numpy as np


def average_ranks(x: np.ndarray) -> np.ndarray:
    """1-based ranks, ties sharing their mean rank (the ranks of the Mann-Whitney U and of Spearman's rho)."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    order = np.argsort(x, kind="mergesort")
    sorted_x = x[order]
    # boundaries of runs of equal values; each run gets the mean of the positions it spans
    starts = np.flatnonzero(np.r_[True, sorted_x[1:] != sorted_x[:-1]])
    ends = np.r_[starts[1:], x.size]
    ranks = np.empty(x.size)
    ranks[order] = np.repeat((starts + ends + 1) / 2.0, ends - starts)
    return ranks


def roc_auc(labels: np.ndarray, scores: np.ndarray) -> float:
    """Area under the ROC curve: the chance that a positive scores above a negative, ties counting half."""
    labels = np.asarray(labels).reshape(-1).astype(bool)
    n_pos, n_neg = int(labels.sum()), int((~labels).sum())
    if n_pos == 0 or n_neg == 0:
        raise ValueError(f"ROC-AUC needs positives and negatives; got {n_pos} and {n_neg}.")
    ranks = average_ranks(scores)
    return float((ranks[labels].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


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
        "roc_auc": roc_auc(labels, scores),
        "goal_prob_mean": float((1.0 / (1.0 + np.exp(-goal_logits))).mean()),
        "non_goal_prob_mean": float((1.0 / (1.0 + np.exp(-non_goal_logits))).mean()),
        "n_goal": int(goal_logits.size),
        "n_non_goal": int(non_goal_logits.size),
    }
