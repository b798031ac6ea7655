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
    return _save(fig, path)


def plot_reward_vs_angle(log_p: np.ndarray, angle_deg: np.ndarray, path: str | Path, title: str,
                         success_deg: float = 5.0) -> Path:
    """Each replay frame's reward against its goal angle, with the mean per 5-degree bin: a reward that tracks
    the task falls with the angle, one that reads something else is flat."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if len(log_p) == 0:
        raise ValueError("plot_reward_vs_angle: no frames to plot")
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    ax.scatter(angle_deg, log_p, s=3, alpha=0.25, color="tab:blue", label=f"replay frames ({len(log_p)})")
    # the largest angle in a bin
    edges = np.arange(0.0, 5.0 * np.floor(float(angle_deg.max()) / 5.0) + 10.0, 5.0)
    idx = np.digitize(angle_deg, edges) - 1
    centres = [(edges[i] + edges[i + 1]) / 2 for i in range(len(edges) - 1) if (idx == i).any()]
    means = [float(log_p[idx == i].mean()) for i in range(len(edges) - 1) if (idx == i).any()]
    ax.plot(centres, means, color="k", marker="o", ms=3, lw=1.2, label="mean per 5 deg")
    ax.axvline(success_deg, color="tab:green", lw=0.8, ls="--", label=f"success ({success_deg:g} deg)")
    ax.set_xlabel("goal angle (deg)")
    ax.set_ylabel("log p(goal | o)")
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=9)
    return _save(fig, path)


def _save(fig, path: str | Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
