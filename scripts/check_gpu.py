#!/usr/bin/env python
"""A short end-to-end check of the paper's pixel configuration on a GPU: the RLPD pixel learner, the VICE
classifier and the REBOOT loop itself, each for a few hundred steps on the device, printing one JSON line.

    python scripts/check_gpu.py                      # on a machine with CUDA; under 5 minutes on one H100
    python scripts/check_gpu.py --device=cpu --loop_steps=40 --seconds=1 --sizes 64 \
        --batch_size=16  # on a CPU

What it runs (two cameras, MobileNetV3-Small encoders as in the paper's appendix, random initialisation):
- `learner_updates_per_s_<px>`: RLPD updates (UTD 4, batch 256, 50/50 prior/online) at 64 and 128 px;
- `vice_updates_per_s_<px>`: VICE steps (256 goals + 256 replay, mixup, gradient penalty) at 64 and 128 px;
- `loop`: `reboot-train` on the sim twin with pixels, live VICE rewards, a prior buffer and the learner on the
  device, `loop_steps` environment steps (goal images collected first, a prior run recorded first).
Without CUDA it prints a message and exits 0, so it can sit in any script.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

CAMERAS = ("overhead", "palm")


def _features(px: int):
    from lerobot.configs.types import FeatureType, PolicyFeature

    feats = {"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(19,))}
    for cam in CAMERAS:
        feats[f"observation.images.{cam}"] = PolicyFeature(type=FeatureType.VISUAL, shape=(3, px, px))
    return feats


def _filled_buffer(feats, seed: int, n: int = 2000):
    from reboot_lerobot.learner.buffer import ReplayBuffer

    rng = np.random.default_rng(seed)
    buf = ReplayBuffer.from_features(n, feats, 16)
    ep_len = 40
    for _ in range(n // ep_len):
        obs = {
            k: (
                rng.integers(0, 256, (ep_len + 1, *f.shape), dtype=np.uint8)
                if len(f.shape) == 3
                else rng.standard_normal((ep_len + 1, *f.shape)).astype(np.float32)
            )
            for k, f in feats.items()
        }
        buf.add_episode(obs, rng.uniform(-1, 1, (ep_len, 16)), rng.standard_normal(ep_len),
                        np.zeros(ep_len, bool), np.arange(ep_len) == ep_len - 1)
    return buf


def _rate(step, seconds: float, sync) -> float:
    step()  # warm-up: cuDNN autotuning, allocator
    sync()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step()
        n += 1
    sync()
    return n / (time.perf_counter() - t0)


def bench_learner(px: int, device: str, seconds: float, sync, batch_size: int) -> float:
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy

    from reboot_lerobot.learner.buffer import MixedSampler
    from reboot_lerobot.learner.rlpd import RLPDLearner

    feats = _features(px)
    cfg = RLPDConfig(
        input_features=feats,
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(16,))},
        image_encoder="mobilenet_v3_small",
        device=device,
        batch_size=batch_size,
        push_to_hub=False,
    )
    learner = RLPDLearner(RLPDPolicy(cfg), seed=0)
    sampler = MixedSampler(_filled_buffer(feats, 0), _filled_buffer(feats, 1))
    rng = np.random.default_rng(0)
    n = cfg.batch_size * cfg.utd_ratio
    return _rate(lambda: learner.update(sampler.sample(n, rng, minibatches=cfg.utd_ratio)), seconds, sync)


def bench_vice(px: int, device: str, seconds: float, sync, batch_size: int) -> float:
    from lerobot_policy_vice import ViceConfig, ViceRewardModel

    from reboot_lerobot.rewards import ViceTrainer

    policy = ViceRewardModel(
        ViceConfig(cameras=list(CAMERAS), image_size=px, device=device, push_to_hub=False)
    )
    trainer = ViceTrainer(policy, seed=0, batch_size=batch_size)
    g = torch.Generator().manual_seed(0)

    def images(n: int) -> dict[str, torch.Tensor]:
        return {
            f"observation.images.{c}": torch.randint(0, 256, (n, 3, px, px), dtype=torch.uint8, generator=g)
            for c in CAMERAS
        }

    goals, replay = images(batch_size), images(batch_size)
    rate = _rate(lambda: trainer.update(goals, replay), seconds, sync)
    trainer.reward(replay)  # inference on the device too
    return rate


def run_loop(device: str, steps: int, root: Path, batch_size: int, goal_frames: int) -> dict[str, float]:
    """Goal images, then a short prior run and a buffer-initialised run of the loop, pixels + VICE on
    `device`."""
    from lerobot.robots.utils import make_robot_from_config

    import reboot_lerobot.hand  # noqa: F401  (registers the robots)
    from reboot_lerobot.data.goals import GoalProcedure, collect_goals, goal_writer
    from reboot_lerobot.loop.autonomous import train
    from reboot_lerobot.loop.config import PriorSourceConfig
    from reboot_lerobot.loop.scales import SimScale, sim_train_config
    from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig

    scale = SimScale(image_size=64, episode_steps=min(20, steps), start_steps=min(100, steps // 2),
                     eval_every=steps, eval_episodes=2, pixels=True,
                     policy=replace(SimScale().policy, batch_size=batch_size, device=device),
                     goals_root=str(root / "goals"))
    t0 = time.perf_counter()
    for task in ("three_prong_pose_a", "three_prong_pose_b"):
        proc = GoalProcedure(num_frames=goal_frames, frames_per_round=25)
        robot = make_robot_from_config(RebootHandSimConfig(object="three_prong", image_size=64))
        robot.connect()
        try:
            with goal_writer(root / "goals" / task, f"local/goals_{task}", task, 64, True, "image", proc,
                             robot_type=robot.name, source="check_gpu") as writer:
                collect_goals(robot, task, writer, proc, rng=np.random.default_rng(0))
        finally:
            robot.disconnect()
    goals_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    train(sim_train_config(scale, "three_prong_pose_a", root / "a", seed=0, steps=steps))
    prior = [PriorSourceConfig(root=str(root / "a" / "replay"), reward="relabel")]
    rows = train(sim_train_config(scale, "three_prong_pose_b", root / "b", seed=0, steps=steps, prior=prior))
    loop_s = time.perf_counter() - t1
    return {
        "goal_images_s": round(goals_s, 1),
        "loop_s": round(loop_s, 1),
        "loop_env_steps_per_s": round(2 * steps / loop_s, 2),
        "loop_final_eval": rows[-1] if rows else None,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cuda", help="cuda (default) or cpu, to exercise the same code paths")
    ap.add_argument("--seconds", type=float, default=15.0, help="timed seconds per learner/VICE figure")
    ap.add_argument("--loop_steps", type=int, default=300, help="environment steps of each loop run")
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    ap.add_argument(
        "--batch_size", type=int, default=256, help="RLPD minibatch and VICE half-batch (the paper: 256)"
    )
    ap.add_argument(
        "--goal_frames", type=int, default=50, help="goal images per task (25 per round) for VICE"
    )
    args = ap.parse_args(argv)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print(
            json.dumps(
                {
                    "gpu": False,
                    "message": "no CUDA device visible to torch; nothing checked. Run this on a "
                    "GPU machine, or pass --device=cpu to exercise the same code paths slowly.",
                }
            )
        )
        return 0
    sync = torch.cuda.synchronize if args.device.startswith("cuda") else (lambda: None)
    t0 = time.perf_counter()
    out: dict[str, object] = {
        "gpu": args.device.startswith("cuda"),
        "device": args.device,
        "device_name": torch.cuda.get_device_name() if args.device.startswith("cuda") else "cpu",
        "torch": torch.__version__,
    }
    for px in args.sizes:
        out[f"learner_updates_per_s_{px}"] = round(bench_learner(px, args.device, args.seconds, sync,
                                                                 args.batch_size), 2)
        out[f"vice_updates_per_s_{px}"] = round(
            bench_vice(px, args.device, args.seconds, sync, args.batch_size), 2
        )
    with tempfile.TemporaryDirectory(prefix="reboot_check_gpu_") as tmp:
        out["loop"] = run_loop(args.device, args.loop_steps, Path(tmp), args.batch_size, args.goal_frames)
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
