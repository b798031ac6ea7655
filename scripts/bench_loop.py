#!/usr/bin/env python
"""Benchmark: the in-hand loop with VICE rewards against the same loop with ground-truth rewards, side by side.

Same task, learner (RLPD, UTD 4, batch 256, state policy), seed, horizon and cameras (both, 64 px, rendered
and stored in both runs); only `reward.type` differs. The VICE run trains its classifier once per episode on
goal images vs online replay and relabels every online row of every update (through the relabel cache unless
`--no_cache`). `--prior_root` adds a same-object prior (`reward: relabel`) to both runs: with buffer
initialisation the classifier also relabels those rows, which is the paper's case (Pose A's 168k transitions
seeding Pose B). Where the time goes is printed per run: classifier inference, classifier steps, the rest.

    python scripts/bench_loop.py --steps 900 [--rounds 2] [--prior_transitions 10000] [--uncached_steps 450]

The goal set is collected first (`reboot-collect-goals` at 64 px) unless `--goal_root` holds one. The last
line is one JSON object with `ground_truth_env_steps_per_s`, `vice_env_steps_per_s` and their ratio.
"""  # noqa: E501

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

TASK = "three_prong_pose_a"


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _config(args, out: Path, reward: str, goal_root: Path, steps: int, cache: bool = True):
    from lerobot_policy_rlpd import RLPDConfig

    from reboot_lerobot.learner.prior_config import PriorSourceConfig
    from reboot_lerobot.loop.config import LearnerConfig, RebootTrainConfig, ResetConfig, RewardConfig
    from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig

    prior = [PriorSourceConfig(root=args.prior_root, reward="relabel")] if args.prior_root else []
    rc = (RewardConfig(type="vice", goal_root=str(goal_root), vice_score_cache=cache) if reward == "vice"
          else RewardConfig(type="ground_truth"))
    return RebootTrainConfig(
        task=TASK,
        robot=RebootHandSimConfig(object="three_prong", image_size=64),
        output_dir=str(out),
        prior=prior,
        reward=rc,
        reset=ResetConfig(mode="oracle"),
        learner=LearnerConfig(use_images=False, use_object_state=True),
        policy=RLPDConfig(push_to_hub=False, batch_size=256, utd_ratio=4),
        total_env_steps=steps,
        episode_steps=args.episode_steps,
        start_steps=args.start_steps,
        eval_every=steps,
        eval_episodes=1,
        seed=0,
        freeze_at_end=False,
        tensorboard=False,
        torch_threads=args.threads,
    )


class _Timed:
    """Wall-clock spent inside a callable (the classifier's inference or its training step)."""

    def __init__(self, fn):
        self.fn, self.seconds, self.calls = fn, 0.0, 0

    def __call__(self, *a, **kw):
        t0 = time.perf_counter()
        try:
            return self.fn(*a, **kw)
        finally:
            self.seconds += time.perf_counter() - t0
            self.calls += 1


def run(cfg) -> dict:
    from reboot_lerobot.learner.machine_tuning import tune_for_training
    from reboot_lerobot.loop.autonomous import RebootTrainer

    # as reboot-train tunes its process
    tune_for_training(cfg.torch_threads, cfg.policy.device, cfg.policy.compile)
    trainer = RebootTrainer(cfg)
    # where the time goes: acting (simulation, rendering, policy), recording (replay dataset), learning (RLPD
    # updates, including the relabelling inside them), evaluating; classifier time is also counted on its own
    actor = trainer.episodes.actor
    timers = {"acting_s": _Timed(actor.episode), "recording_s": _Timed(trainer._record),
              "learning_s": _Timed(trainer.learner.update), "evaluating_s": _Timed(trainer.evaluate)}
    actor.episode, trainer._record = timers["acting_s"], timers["recording_s"]
    trainer.learner.update, trainer.evaluate = timers["learning_s"], timers["evaluating_s"]
    vice = getattr(trainer.reward, "trainer", None)
    if vice is not None:
        timers |= {"classifier_inference_s": _Timed(vice.reward), "classifier_steps_s": _Timed(vice.update)}
        vice.reward, vice.update = timers["classifier_inference_s"], timers["classifier_steps_s"]
    t0 = time.perf_counter()
    trainer.run()
    wall = time.perf_counter() - t0
    steps = int(trainer.counters["env_steps"])
    out = {"env_steps": steps, "wall_s": round(wall, 1), "env_steps_per_s": round(steps / wall, 3),
           **{k: round(t.seconds, 1) for k, t in timers.items()}}
    # training episodes (evaluation's apart)
    out["acting_s"] = round(out["acting_s"] - out["evaluating_s"], 1)
    # the rest: resets, checkpoints, the classifier step's sampling, the final flush and card
    out["other_s"] = round(
        wall
        - sum(
            out[k]
            for k in ("acting_s", "recording_s", "learning_s", "evaluating_s", "classifier_steps_s")
            if k in out
        ),
        1,
    )
    cache = getattr(trainer.learner.reward_fn, "stats", None)
    if cache is not None:
        out.update({k.split("/")[-1]: round(v, 3) for k, v in cache().items()})
    return out


def record_random_prior(args, out: Path, goal_root: Path) -> Path:
    """A same-object replay of uniformly random joint targets, recorded once through the loop (no
    learning)."""
    from dataclasses import replace

    from reboot_lerobot.loop.autonomous import RebootTrainer

    if not (out / "done.json").exists():
        n = args.prior_transitions
        print(f"recording a {n}-transition random prior into {out}", flush=True)
        cfg = _config(
            argparse.Namespace(**{**vars(args), "prior_root": None}), out, "ground_truth", goal_root, n
        )
        RebootTrainer(replace(cfg, start_steps=n, eval_every=n + 1, seed=1)).run()
        (out / "done.json").write_text(json.dumps({"transitions": n}))
    return out / "replay"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=1500, help="environment steps per run")
    p.add_argument("--start_steps", type=int, default=300, help="random steps before the first update")
    p.add_argument("--episode_steps", type=int, default=150, help="the skill protocol's Pose A horizon")
    p.add_argument("--uncached_steps", type=int, default=0,
                   help="also run VICE without the relabel cache for this many steps (0: skip; it is slow)")
    p.add_argument("--prior_root", default=None, help="a same-object replay dataset to seed both runs with")
    p.add_argument(
        "--prior_transitions",
        type=int,
        default=0,
        help="without --prior_root: record this many random-action transitions (64 px, both cameras) "
        "as the prior; the classifier's cost does not depend on what the frames show",
    )
    p.add_argument("--goal_root", default=None, help="a 64 px goal set of the task (collected when missing)")
    p.add_argument("--goal_frames", type=int, default=200)
    p.add_argument("--rounds", type=int, default=2, help="pairs of runs, in alternating order")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads per run (1: a shared box oversubscribes 2-thread inference 5-10x)")
    p.add_argument("--output_dir", default=None)
    args = p.parse_args()

    root = Path(args.output_dir or tempfile.mkdtemp(prefix="bench_loop_"))
    goal_root = Path(args.goal_root) if args.goal_root else root / "goals"
    if not (goal_root / "meta" / "info.json").exists():
        from reboot_lerobot.cli.collect_goals import CollectGoalsConfig, collect
        from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig

        print(f"collecting {args.goal_frames} goal frames into {goal_root}", flush=True)
        collect(CollectGoalsConfig(robot=RebootHandSimConfig(object="three_prong", image_size=64), task=TASK,
                                   root=str(goal_root), num_frames=args.goal_frames))
    if args.prior_transitions and not args.prior_root:
        args.prior_root = str(record_random_prior(args, root / "prior", goal_root))
    load_before = os.getloadavg()
    result: dict = {
        "cpu": _cpu_name(),
        "cores": os.cpu_count(),
        "task": TASK,
        "episode_steps": args.episode_steps,
        "start_steps": args.start_steps,
        "prior_root": args.prior_root,
    }
    # rounds alternate the order (GT, VICE, then VICE, GT, ...) so that a change of load hits both; the
    # figures are each run's, and the ratio is of the per-reward means
    pairs = [("ground_truth", "ground_truth"), ("vice", "vice")]
    runs = [(f"{name}_r{r}", reward, args.steps, True)
            for r in range(args.rounds) for name, reward in (pairs if r % 2 == 0 else pairs[::-1])]
    if args.uncached_steps:
        runs.append(("vice_uncached", "vice", args.uncached_steps, False))
    for name, reward, steps, cache in runs:
        print(f"{name}: {steps} env steps", flush=True)
        result[name] = run(_config(args, root / name, reward, goal_root, steps, cache))
        print(f"{name}: {json.dumps(result[name])}", flush=True)
    result["load_before"] = [round(x, 2) for x in load_before]
    result["load_after"] = [round(x, 2) for x in os.getloadavg()]

    def mean_rate(reward: str) -> float:
        rates = [result[f"{reward}_r{r}"]["env_steps_per_s"] for r in range(args.rounds)]
        return round(sum(rates) / len(rates), 3)

    gt, vice = mean_rate("ground_truth"), mean_rate("vice")
    result.update(
        ground_truth_env_steps_per_s=gt, vice_env_steps_per_s=vice, vice_over_ground_truth=round(vice / gt, 3)
    )
    if args.uncached_steps:
        result["vice_uncached_env_steps_per_s"] = result["vice_uncached"]["env_steps_per_s"]
    print(json.dumps(result))


if __name__ == "__main__":
    main()
