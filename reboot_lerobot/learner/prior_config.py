"""Which prior datasets seed the prior buffer (`--prior`), shared by `reboot-train` and `reboot-rl-gym`."""

from __future__ import annotations

from dataclasses import dataclass

from reboot_lerobot.checks import require

PRIOR_REWARDS = ("frozen", "relabel")


@dataclass
class PriorSourceConfig:
    """One prior dataset for buffer initialisation (a local root or a Hub repo id from the Hub cache)."""

    repo_id: str | None = None
    root: str | None = None
    # A Hub branch, tag or commit of `repo_id` (None: LeRobot's rule, the `v3.0` tag; docs/hub.md).
    revision: str | None = None
    # "relabel": same object, the live reward relabels its rows; "frozen": another object, its frozen rewards
    # stay.
    reward: str = "frozen"
    # Transitions drawn uniformly from this dataset (None: all of it). The paper's ablation: 30k vs 60k.
    num_transitions: int | None = None

    def __post_init__(self) -> None:
        if self.repo_id is None and self.root is None:
            raise ValueError("prior source needs repo_id (Hub cache) or root (local folder)")
        if self.reward not in PRIOR_REWARDS:
            raise ValueError(
                f"prior.reward={self.reward!r}: use 'relabel' (same object) or 'frozen' (other object)"
            )
        if self.num_transitions is not None:
            require(
                self.num_transitions >= 1,
                "prior.num_transitions",
                self.num_transitions,
                ">= 1 (or None: all)",
            )

    def to_source(self):
        """The data layer's `PriorSource` for this dataset (`load_prior` reads it)."""
        from reboot_lerobot.data.prior import PriorSource

        return PriorSource(repo_id=self.repo_id, root=self.root, relabel=self.reward == "relabel",
                           num_transitions=self.num_transitions, revision=self.revision)
