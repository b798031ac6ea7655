"""Test-wide settings: offline Hub, a private HF cache per session, headless GL before mujoco is imported."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

os.environ["HF_HUB_OFFLINE"] = "1"
os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
_HF_HOME = Path(tempfile.mkdtemp(prefix="reboot-test-hf-"))
os.environ["HF_HOME"] = str(_HF_HOME)
os.environ["HF_LEROBOT_HOME"] = str(_HF_HOME / "lerobot")
os.environ["HF_LEROBOT_CALIBRATION"] = str(_HF_HOME / "calibration")

import reboot_lerobot  # noqa: E402,F401  (sets the GL defaults before any test imports mujoco)
