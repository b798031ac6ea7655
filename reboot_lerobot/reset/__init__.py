"""Reset policies: demo recording, lerobot-train runs, the 80/20 runtime mixture and its runner, sim
evaluation. Layer 5 (beside rewards, which it does not import): may import hand, tasks, sim, teleop and
data."""

from reboot_lerobot.reset.mixture import MULTI_OBJECT, SINGLE_OBJECT, ResetMixture, ResetResult, ResetRunner

__all__ = ["MULTI_OBJECT", "SINGLE_OBJECT", "ResetMixture", "ResetResult", "ResetRunner"]
