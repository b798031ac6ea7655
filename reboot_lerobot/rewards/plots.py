"""Held-out score histograms: how far apart the classifier puts goal and non-goal frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_score_histograms(
    goal_logits: np.ndarray, non_goal_logits: np.ndarray, path: str | Path, title: str
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    lo = float(min(goal_logits.min(), non_goal_logits.min()))
    hi = float(max(goal_logits.max(), non_goal_logits.max()))
    bins = np.linspace(lo, hi if hi > lo else lo + 1.0, 40)
    axes[0].hist(
        non_goal_logits, bins=bins, alpha=0.6, label=f"non-goal ({len(non_goal_logits)})", color="tab:red"
    )
    axes[0].hist(goal_logits, bins=bins, alpha=0.6, label=f"goal ({len(goal_logits)})", color="tab:green")
    axes[0].axvline(0.0, color="k", lw=0.8)
    axes[0].set_xlabel("logit")
    axes[0].legend(fontsize=8)
    pb = np.linspace(0, 1, 41)
    sig = lambda z: 1.0 / (1.0 + np.exp(-z))  # noqa: E731
    axes[1].hist(sig(non_goal_logits), bins=pb, alpha=0.6, color="tab:red")
    axes[1].hist(sig(goal_logits), bins=pb, alpha=0.6, color="tab:green")
    axes[1].set_xlabel("p(goal | o)")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
