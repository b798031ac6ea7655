#!/usr/bin/env python
"""Task transfer (paper Fig. 5a, Question 2): 3-prong Pose B with the buffer initialised from Pose A's replay
data (same object: relabelled by the live reward) vs Pose B from scratch, several seeds.

    python scripts/reproduce_task_transfer.py --seeds='[0,1,2]' --steps=8000            # CPU, state-based
    python scripts/reproduce_task_transfer.py --scale.pixels=true \
        --scale.policy.device=cuda   # GPU, pixels + VICE

`--prior=learned` (default, the paper's procedure): the prior is the replay of a Pose A RLPD run from scratch.
`--prior=scripted`: the prior is Pose A episodes of the scripted rotation expert
(`sim.scripted.ScriptedRotate`, a finger gait found by `search_rotation_gait`, noisy actions) through the same
loop, standing in for the replay of a Pose A run that had learned to turn the valve, which the CPU cannot
train; its arm is `buffer_init_scripted` and its reports go to report_scripted/ and report_scripted_angle/.
`--prior=existing --prior_root=<replay>`: reuse any earlier run's replay dataset as the prior (no prior run),
e.g. a run that has learned its task; `--target` picks the task to learn (Pose B by default, or Pose A).

    python scripts/reproduce_task_transfer.py --prior=scripted --steps=12000 --seeds='[0,1]' \
      --scale.eval_every=1000 --scale.eval_episodes=20 --scale.policy.compile=true \
      --scale.policy.bf16_matmul=true

`--arms='[buffer_init]'` trains the prior and the buffer-init arm only, to compare with scratch runs of the
same config trained elsewhere (scripts/report_from_eval_csv.py builds the reports from both arms' eval CSVs).

The Pose A run (seed 0) goes first; the Pose B scratch runs fill the other workers meanwhile (`--scale.jobs`),
and the buffer-init runs start once Pose A has finished. Writes one report per threshold:
<output_dir>/report/ (the paper's success rate) and <output_dir>/report_angle/ (mean final goal angle,
degrees), each with curves.png, results.md and results.json.
"""

from dataclasses import dataclass, field
from pathlib import Path

import draccus

import reboot_lerobot  # noqa: F401
from reboot_lerobot.loop.config import PriorSourceConfig
from reboot_lerobot.loop.harness import Arm, grid, replay_of, run_arms
from reboot_lerobot.loop.report import write_success_and_angle_reports
from reboot_lerobot.loop.scales import ExperimentScale, sim_train_config
from reboot_lerobot.loop.scripted_prior import scripted_prior_replay


@dataclass
class TaskTransferConfig:
    output_dir: str = "outputs/reproduce/task_transfer"
    scale: ExperimentScale = field(default_factory=ExperimentScale)
    prior_steps: int = 8000  # Pose A run that provides the prior data
    steps: int = 8000  # budget of each Pose B run
    prior_transitions: int | None = None  # None: all of Pose A's data (the paper: 60k of 168k)
    # learned: a Pose A RLPD run; scripted: the scripted rotation expert on Pose A; existing: prior_root
    prior: str = "learned"
    prior_root: str | None = None  # prior=existing: the replay dataset to reuse (same object, relabelled)
    target: str = "three_prong_pose_b"  # the task learned with and without buffer initialisation
    prior_noise: float = 0.1  # scripted: Gaussian action noise, as a fraction of each joint's half-range
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    threshold: float = 0.3  # success rate
    # Mean final goal angle (deg) of the evaluation episodes: progress below the 5 deg success line. Random
    # joint targets leave Pose B's evaluation starts at about 35 deg.
    angle_threshold: float = 25.0
    # Which Pose B arms to train: leaving scratch out reuses scratch runs trained elsewhere (the positive
    # control's scratch arm is the same config at the same --steps and --scale); the reports are then built
    # with scripts/report_from_eval_csv.py.
    arms: list[str] = field(default_factory=lambda: ["buffer_init", "scratch"])


@draccus.wrap()
def main(cfg: TaskTransferConfig) -> None:
    if cfg.prior not in ("learned", "scripted", "existing"):
        raise ValueError(
            f"prior={cfg.prior!r}: choose learned (a Pose A RLPD run), scripted (the rotation expert) "
            f"or existing (with prior_root)"
        )
    if (cfg.prior == "existing") != (cfg.prior_root is not None):
        raise ValueError(
            "prior_root goes with prior=existing (the replay dataset to reuse), and only with it"
        )
    if cfg.target not in ("three_prong_pose_a", "three_prong_pose_b"):
        raise ValueError(f"target={cfg.target!r}: choose three_prong_pose_a or three_prong_pose_b")
    if cfg.prior != "existing" and cfg.target != "three_prong_pose_b":
        raise ValueError(
            f"prior={cfg.prior} is Pose A data, so target must be three_prong_pose_b; reuse another "
            f"task's replay for Pose A with prior=existing --prior_root=<replay>"
        )
    if not cfg.arms or set(cfg.arms) - {"buffer_init", "scratch"}:
        raise ValueError(f"arms={cfg.arms}: list buffer_init and/or scratch")
    out = Path(cfg.output_dir)
    root = out / "runs"
    s = cfg.scale
    scratch = Arm("scratch", lambda seed, o: sim_train_config(s, cfg.target, o, seed, cfg.steps))
    if cfg.prior == "learned":
        pose_a = Arm(
            "pose_a", lambda seed, o: sim_train_config(s, "three_prong_pose_a", o, seed, cfg.prior_steps)
        )
        prior_root, ours, suffix = replay_of(root, "pose_a"), "buffer_init", ""
    elif cfg.prior == "scripted" and "buffer_init" not in cfg.arms:
        # no prior to record for scratch alone
        prior_root, ours, suffix = None, "buffer_init_scripted", "_scripted"
    elif cfg.prior == "scripted":
        replay = scripted_prior_replay(
            s,
            "three_prong_pose_a",
            root / "pose_a_scripted" / "seed0",
            cfg.prior_steps,
            cfg.prior_noise,
            root / "rotation_gait.json",
        )
        prior_root, ours, suffix = replay, "buffer_init_scripted", "_scripted"
    else:
        prior_root, ours, suffix = cfg.prior_root, "buffer_init", ""
    prior = ([] if prior_root is None else
             [PriorSourceConfig(root=prior_root, reward="relabel", num_transitions=cfg.prior_transitions)])
    buffer_init = Arm(ours, lambda seed, o: sim_train_config(s, cfg.target, o, seed, cfg.steps, prior=prior),
                      after="pose_a" if cfg.prior == "learned" else None)
    # the prior run first with a scratch run beside it, then every seed of both Pose B arms (submission order)
    first = cfg.seeds[0]
    runs = [(scratch, first), (buffer_init, first), *grid([buffer_init, scratch], cfg.seeds[1:])]
    runs = [(arm, seed) for arm, seed in runs if arm.name == ours and "buffer_init" in cfg.arms
            or arm.name == "scratch" and "scratch" in cfg.arms]
    if cfg.prior == "learned" and "buffer_init" in cfg.arms:
        runs.insert(0, (pose_a, 0))
    results = run_arms(runs, root, jobs=s.jobs, ray_address=s.ray_address)
    if set(cfg.arms) != {"buffer_init", "scratch"}:
        print(
            f"trained {cfg.arms} only: build the reports with scripts/report_from_eval_csv.py "
            f"(--ours={ours}) "
            f"from {root}/<arm>/seed<N>/eval.csv and the other arm's eval CSVs"
        )
        return
    results = {name: results[name] for name in (ours, "scratch")}
    reports = write_success_and_angle_reports(
        results,
        out / f"report{suffix}",
        f"Task transfer on the 3-prong: {cfg.target}, prior {cfg.prior}",
        [(ours, "scratch")],
        cfg.steps,
        cfg.threshold,
        cfg.angle_threshold,
    )
    print({metric: r["speedups"] for metric, r in reports.items()})


if __name__ == "__main__":
    main()
