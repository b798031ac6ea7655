"""VICE throughput: classifier updates/s at batch 512 (256 goals + 256 replay) for 64 and 128 px inputs, and
relabel throughput (observations/s through `ViceTrainer.reward`, what freezing a 60k-transition prior costs).

    .venv/bin/python scripts/bench_vice.py --cameras='[overhead, palm]' --steps=3 --threads=2

The last line is one JSON object: {"updates_per_s_64": .., "updates_per_s_128": .., "relabel_fps": .., ...}.
Inputs are random uint8 frames (the cost does not depend on the pixels). The load average is printed because
the cores may be shared.
"""

import json
import os
import time
from dataclasses import dataclass, field

import draccus
import numpy as np

import reboot_lerobot  # noqa: F401
from reboot_lerobot.data.schemas import image_key


@dataclass
class BenchViceConfig:
    cameras: list[str] = field(default_factory=lambda: ["overhead", "palm"])
    sizes: list[int] = field(default_factory=lambda: [64, 128])
    goals_per_batch: int = 256
    replay_per_batch: int = 256
    steps: int = 3  # timed updates per size, after `warmup`
    warmup: int = 1
    relabel_size: int = 64
    relabel_frames: int = 2048
    relabel_batch_size: int = 256
    width_mult: float = 1.0
    freeze_encoder: bool = False
    threads: int | None = None
    device: str = "cpu"


def _obs(keys: list[str], n: int, size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {k: rng.integers(0, 256, (n, 3, size, size), dtype=np.uint8) for k in keys}


def _sync(device: str) -> None:
    import torch

    if device.startswith("cuda"):
        torch.cuda.synchronize()


@draccus.wrap()
def main(cfg: BenchViceConfig) -> dict:
    import torch
    from lerobot_policy_vice import ViceConfig, ViceRewardModel
    from tqdm import tqdm

    from reboot_lerobot.rewards import ViceTrainer

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    rng = np.random.default_rng(0)
    keys = [image_key(c) for c in cfg.cameras]
    load_before = os.getloadavg()
    result: dict = {}
    trainer = None
    for size in cfg.sizes:
        vcfg = ViceConfig(
            cameras=cfg.cameras,
            image_size=size,
            width_mult=cfg.width_mult,
            freeze_encoder=cfg.freeze_encoder,
            device=cfg.device,
        )
        trainer = ViceTrainer(ViceRewardModel(vcfg), seed=0)
        goal = _obs(keys, cfg.goals_per_batch, size, rng)
        replay = _obs(keys, cfg.replay_per_batch, size, rng)
        for _ in range(cfg.warmup):
            trainer.update(goal, replay)
        _sync(cfg.device)
        t0 = time.perf_counter()
        for _ in tqdm(range(cfg.steps), desc=f"updates {size}px", leave=False):
            trainer.update(goal, replay)
        _sync(cfg.device)
        ups = cfg.steps / (time.perf_counter() - t0)
        result[f"updates_per_s_{size}"] = round(ups, 4)
        print(
            f"{size} px, {len(keys)} camera(s), batch {cfg.goals_per_batch}+{cfg.replay_per_batch}: "
            f"{ups:.3f} updates/s"
        )
        if size == cfg.relabel_size:
            obs = _obs(keys, cfg.relabel_frames, size, rng)
            trainer.reward(_obs(keys, cfg.relabel_batch_size, size, rng))  # warm-up
            _sync(cfg.device)
            t0 = time.perf_counter()
            r = trainer.reward(obs, batch_size=cfg.relabel_batch_size)
            _sync(cfg.device)
            fps = len(r) / (time.perf_counter() - t0)
            result["relabel_fps"] = round(fps, 1)
            result["relabel_60k_s"] = round(60000 / fps, 1)
            print(f"relabel at {size} px: {fps:.0f} observations/s (60k transitions in {60000 / fps:.0f} s)")
    result.update(
        cameras=cfg.cameras,
        threads=torch.get_num_threads(),
        device=cfg.device,
        width_mult=cfg.width_mult,
        freeze_encoder=cfg.freeze_encoder,
        loadavg_before=[round(x, 2) for x in load_before],
        loadavg_after=[round(x, 2) for x in os.getloadavg()],
    )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
