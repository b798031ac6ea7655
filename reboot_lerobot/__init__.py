"""reboot-lerobot: REBOOT (Hu, Rovinsky et al., CoRL 2023) on Hugging Face LeRobot."""

import os

# MuJoCo reads MUJOCO_GL at import time, so the headless CPU defaults must be set before anything imports it.
# EGL on Mesa llvmpipe needs no X server; LP_NUM_THREADS=0 renders small frames in the calling thread,
# which is fastest for 64-128 px cameras and safe with several worker processes (docs/simulator.md).
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

__version__ = "0.1.0"
