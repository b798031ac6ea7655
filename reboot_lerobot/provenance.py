"""What a result ran on: the commit, the CPU (model and the flags that change float numerics and speed), the
package versions and whether they are the lock's. Reports write it next to their results.json, because the
same seed and code give other numbers on another CPU or another MuJoCo release (docs/dependencies.md)."""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
LOCK_FILE = REPO_ROOT / "requirements" / "lock.txt"
ENVIRONMENT_FILE = "environment.json"

# Packages whose release can move a figure: the physics, the learner's kernels, the data stack.
KEY_PACKAGES = (
    "mujoco",
    "torch",
    "torchvision",
    "numpy",
    "lerobot",
    "gymnasium",
    "datasets",
    "huggingface-hub",
    "pyarrow",
    "opencv-python-headless",
)
# CPU flags that pick different GEMM kernels (bf16 and AMX paths) or vector widths.
CPU_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_bf16", "amx_tile", "amx_int8")


def cpu_description() -> dict[str, object]:
    model, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
                break
    except OSError:
        pass
    return {"model": model, "cores": os.cpu_count(), "machine": platform.machine(),
            "flags": [f for f in CPU_FLAGS if f in flags]}


def lock_pins(lock_file: Path = LOCK_FILE) -> dict[str, str]:
    """`name==version` lines of the lock (environment markers dropped), names normalised as pip does."""
    pins: dict[str, str] = {}
    if not lock_file.is_file():
        return pins
    for line in lock_file.read_text().splitlines():
        line = line.split("#", 1)[0].split(";", 1)[0].strip()
        if "==" in line and not line.startswith("-"):
            name, _, version = line.partition("==")
            pins[normalise(name)] = version.strip()
    return pins


def normalise(name: str) -> str:
    return name.strip().lower().replace("_", "-").replace(".", "-")


def installed_version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def git_commit(root: Path = REPO_ROOT) -> dict[str, object]:
    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "dirty": bool(status) if status is not None else None}


def environment_record() -> dict[str, object]:
    pins = lock_pins()
    packages = {name: installed_version(name) for name in KEY_PACKAGES}
    off_lock = {name: {"installed": v, "lock": pins.get(normalise(name))} for name, v in packages.items()
                if pins and v is not None and pins.get(normalise(name)) not in (None, v)}
    lock_hash = hashlib.sha256(LOCK_FILE.read_bytes()).hexdigest()[:16] if LOCK_FILE.is_file() else None
    return {
        **git_commit(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu": cpu_description(),
        "packages": packages,
        "lock_sha256_16": lock_hash,
        "packages_off_lock": off_lock,
        "argv": sys.argv,
    }


def write_environment(folder: Path, name: str = ENVIRONMENT_FILE) -> Path:
    """environment.json beside a report's results.json."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(json.dumps(environment_record(), indent=2) + "\n")
    return path
