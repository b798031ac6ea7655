"""Training the paper's two reset policies with stock `lerobot-train` on the reset-demo dataset.

One policy learns from every object's demos, the other from the current object's only (the episodes whose task
is that object, passed as `--dataset.episodes`). Each run is a plain `lerobot-train` subprocess, so its
checkpoints, processors and logs are LeRobot's own and `lerobot-eval`-style tooling reads them.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

MULTI_DIR = "multi_object"


def single_dir(obj: str) -> str:
    return f"single_object_{obj}"


def episodes_of(root: Path, repo_id: str, obj: str) -> list[int]:
    from lerobot.datasets import LeRobotDatasetMetadata

    eps = LeRobotDatasetMetadata(repo_id, root=root).episodes
    picked = [int(i) for i, tasks in zip(eps["episode_index"], eps["tasks"]) if obj in tasks]
    if not picked:
        known = sorted({t for tasks in eps["tasks"] for t in tasks})
        raise ValueError(
            f"the reset demos at {root} have no episode of object {obj!r}; objects there: {known}. "
            "Record some with reboot-record --robot.object=..."
        )
    return picked


def objects_in(root: Path, repo_id: str) -> list[str]:
    from lerobot.datasets import LeRobotDatasetMetadata

    return sorted(
        {t for tasks in LeRobotDatasetMetadata(repo_id, root=root).episodes["tasks"] for t in tasks}
    )


@dataclass
class PolicyArgs:
    """The lerobot-train policy. `act` (stock, ResNet-18 trained from scratch offline) or a plugin type."""

    type: str = "act"
    chunk_size: int = 10
    n_action_steps: int = 5
    # Extra `--policy.*` flags passed through verbatim, e.g. ["--policy.dim_model=256"].
    extra: list[str] = field(default_factory=list)


def policy_flags(p: PolicyArgs, device: str) -> list[str]:
    flags = [f"--policy.type={p.type}", f"--policy.device={device}", "--policy.push_to_hub=false"]
    if p.type == "act":
        flags += ["--policy.pretrained_backbone_weights=null", f"--policy.chunk_size={p.chunk_size}",
                  f"--policy.n_action_steps={p.n_action_steps}"]
    elif p.type == "resetbc":
        flags += [f"--policy.chunk_size={p.chunk_size}", f"--policy.n_action_steps={p.n_action_steps}"]
    return flags + list(p.extra)


def lerobot_train_command(
    root: Path,
    repo_id: str,
    out: Path,
    policy: PolicyArgs,
    steps: int,
    batch_size: int,
    episodes: list[int] | None = None,
    device: str = "cpu",
    num_workers: int = 0,
    seed: int = 1000,
    log_freq: int = 50,
) -> list[str]:
    cmd = [sys.executable, "-m", "lerobot.scripts.lerobot_train",
           f"--dataset.repo_id={repo_id}", f"--dataset.root={root}", "--dataset.video_backend=pyav",
           *policy_flags(policy, device),
           f"--steps={steps}", f"--batch_size={batch_size}", f"--num_workers={num_workers}",
           f"--log_freq={min(log_freq, steps)}", f"--save_freq={steps}", f"--seed={seed}",
           f"--output_dir={out}", "--wandb.enable=false", f"--job_name={out.name}"]
    if episodes is not None:
        cmd.append("--dataset.episodes=[" + ",".join(map(str, episodes)) + "]")
    return cmd


_STEP = re.compile(r"step:(\d+(?:\.\d+)?)([KMB]?)\b")
_LOSS = re.compile(r"loss:(\d+(?:\.\d+)?)")


def _count(num: str, suffix: str) -> int:
    return int(float(num) * {"": 1, "K": 1e3, "M": 1e6, "B": 1e9}[suffix])


@dataclass
class TrainRun:
    output_dir: Path
    seconds: float
    steps: int
    losses: list[float]


def run_lerobot_train(cmd: list[str], steps: int, desc: str, log_path: Path | None = None,
                      torch_threads: int | None = None) -> TrainRun:
    """Run one lerobot-train, showing a progress bar from its step logs; raise with its log tail on failure.

    `torch_threads` caps intra-op threads (OMP_NUM_THREADS); on a shared 2-core box 1 is several times faster
    than oversubscribing.
    """
    import os

    from reboot_lerobot.progress import progress_bar

    env = dict(os.environ)
    if torch_threads:
        env["OMP_NUM_THREADS"] = env["MKL_NUM_THREADS"] = str(torch_threads)

    out = Path(next(a.split("=", 1)[1] for a in cmd if a.startswith("--output_dir=")))
    t0, tail, losses = time.perf_counter(), [], []
    log = open(log_path, "w") if log_path else None
    with progress_bar(total=steps, desc=desc, unit="step") as bar:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
                                env=env)
        assert proc.stdout is not None
        for line in proc.stdout:
            if log:
                log.write(line)
            tail = (tail + [line])[-40:]
            m = _STEP.search(line)
            if m:
                bar.n = min(steps, _count(*m.groups()))
                bar.refresh()
                lm = _LOSS.search(line)
                if lm:
                    losses.append(float(lm.group(1)))
                    bar.set_postfix(loss=lm.group(1))
        rc = proc.wait()
        bar.n = steps if rc == 0 else bar.n
        bar.refresh()
    if log:
        log.close()
    if rc != 0:
        raise RuntimeError(f"lerobot-train failed (exit {rc}) for {out}:\n" + "".join(tail))
    return TrainRun(out, time.perf_counter() - t0, steps, losses)
