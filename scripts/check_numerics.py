#!/usr/bin/env python
"""Learning check for the fast numerics (issue 16, item 3): does RLPD with `torch.compile` + bfloat16 matmuls
(or another `--candidate`) learn a standard Gymnasium task as float32 eager does? Same seeds, same settings,
two arms, through the experiment harness.

    python scripts/check_numerics.py [--seeds='[0,1,2]'] [--steps=2500] [--output_dir=outputs/check_numerics]
    python scripts/check_numerics.py --candidate=compiled_float32   # AVX2-only CPUs' numerics

Writes <output_dir>/report/{curves.png,results.md,results.json}: evaluation return vs environment steps per
arm and the steps each seed needed to reach `threshold`; mean_return_comparison.json: each run's return
averaged over all its evaluations, the arms' difference against the seed spread. "Learns as float32 does"
means within the seed spread.

The in-hand check reports the positive control (`scripts/reproduce_positive_control.py`) run twice, in
compiled bf16 (its default) and in float32 eager on the same source (`--source_replay`), without training
anything:

    python scripts/check_numerics.py \
        --positive_control='[outputs/reproduce/positive_control,outputs/reproduce/positive_control_float32]'

which writes <output_dir>/positive_control/ (success rate) and positive_control_angle/ (mean final goal
angle), each arm of the positive control once per numerics.
"""

import json
from dataclasses import dataclass, field
from pathlib import Path

import draccus
from lerobot_policy_rlpd import RLPDConfig

import reboot_lerobot  # noqa: F401
from reboot_lerobot.learner.gym_train import GymTrainConfig
from reboot_lerobot.learner.metrics import read_eval_csv
from reboot_lerobot.loop.harness import Arm, grid, run_arms
from reboot_lerobot.loop.report import write_report, write_success_and_angle_reports
from reboot_lerobot.loop.statistics import mean_over_run_comparison

# The reference and the candidates, as RLPDConfig fields.
NUMERICS = {"float32_eager": {},
            "compiled_bf16": {"compile": True, "bf16_matmul": True},
            "compiled_float32": {"compile": True}}
CANDIDATES = set(NUMERICS) - {"float32_eager"}


@dataclass
class NumericsCheckConfig:
    output_dir: str = "outputs/check_numerics"
    env: str = "Pendulum-v1"
    steps: int = 2500
    start_steps: int = 300
    eval_every: int = 250
    eval_episodes: int = 3
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    threshold: float = -400.0  # Pendulum: random about -1200, learned above -200
    candidate: str = "compiled_bf16"  # the arm checked against float32 eager: one of CANDIDATES
    jobs: int = 1
    # [compiled bf16 output_dir, float32 eager output_dir] of two positive-control runs: report them, train
    # nothing
    positive_control: list[str] | None = None
    success_threshold: float = 0.3  # the positive control's thresholds
    angle_threshold: float = 25.0

    def __post_init__(self) -> None:
        if self.candidate not in CANDIDATES:
            raise ValueError(f"candidate={self.candidate}: choose one of {sorted(CANDIDATES)}")
        if self.positive_control is not None:
            if len(self.positive_control) != 2:
                raise ValueError(f"positive_control={self.positive_control}: give two output folders, "
                                 f"[compiled bf16, float32 eager]")
            for folder in self.positive_control:
                if not (Path(folder) / "runs").is_dir():
                    raise ValueError(
                        f"positive_control: {folder} has no runs/ folder; run "
                        f"scripts/reproduce_positive_control.py with --output_dir={folder} first"
                    )


def _gym_config(cfg: NumericsCheckConfig, seed: int, out: Path, numerics: str) -> GymTrainConfig:
    policy = RLPDConfig(push_to_hub=False, utd_ratio=2, batch_size=128, actor_hidden_dims=[64, 64],
                        critic_hidden_dims=[64, 64], **NUMERICS[numerics])
    return GymTrainConfig(
        env=cfg.env,
        steps=cfg.steps,
        start_steps=cfg.start_steps,
        eval_every=cfg.eval_every,
        eval_episodes=cfg.eval_episodes,
        seed=seed,
        output_dir=out,
        policy=policy,
        progress=False,
    )


def _numerics_of(run: Path) -> str:
    """compiled_bf16 / float32_eager / ..., from the policy config the run saved."""
    cfg = json.loads((run / "checkpoints" / "last" / "policy" / "config.json").read_text())
    return ("compiled" if cfg.get("compile") else "eager") + (
        "_bf16" if cfg.get("bf16_matmul") else "_float32"
    )


def positive_control_results(folders: list[str]) -> dict[str, list[dict[str, float]]]:
    """Every finished (done.json) scratch and buffer-init run of both positive controls, by arm and
    numerics."""
    results: dict[str, list[dict[str, float]]] = {}
    for folder, numerics in zip(folders, ("compiled_bf16", "float32_eager")):
        for arm in ("scratch", "buffer_init"):
            for run in sorted((Path(folder) / "runs" / arm).glob("seed*")):
                if (run / "done.json").exists():
                    found = _numerics_of(run)
                    if (
                        found
                        != {"compiled_bf16": "compiled_bf16", "float32_eager": "eager_float32"}[numerics]
                    ):
                        raise SystemExit(f"{run} ran {found}, not {numerics}: positive_control takes "
                                         f"[compiled bf16 folder, float32 eager folder], in that order")
                    seed = float(run.name.removeprefix("seed"))
                    rows = [{**r, "seed": seed} for r in read_eval_csv(run / "eval.csv")]
                    results.setdefault(f"{arm}_{numerics}", []).extend(rows)
    return results


def report_positive_control(cfg: NumericsCheckConfig) -> None:
    results = positive_control_results(cfg.positive_control)
    if not results:
        raise SystemExit(f"no finished runs under {cfg.positive_control}")
    budget = max(r["env_steps"] for rows in results.values() for r in rows)
    pairs = [(f"{arm}_compiled_bf16", f"{arm}_float32_eager") for arm in ("scratch", "buffer_init")]
    # the control itself
    pairs += [(f"buffer_init_{n}", f"scratch_{n}") for n in ("compiled_bf16", "float32_eager")]
    comparisons = [(a, b) for a, b in pairs if a in results and b in results]
    write_success_and_angle_reports(results, Path(cfg.output_dir) / "positive_control",
                                    "In-hand positive control: compiled bf16 vs float32 eager", comparisons,
                                    budget, cfg.success_threshold, cfg.angle_threshold)


@draccus.wrap()
def main(cfg: NumericsCheckConfig) -> None:
    if cfg.positive_control is not None:
        report_positive_control(cfg)
        return
    out = Path(cfg.output_dir)
    cand = cfg.candidate
    arms = [Arm("float32_eager", lambda seed, o: _gym_config(cfg, seed, o, "float32_eager")),
            Arm(cand, lambda seed, o: _gym_config(cfg, seed, o, cand))]
    results = run_arms(grid(arms, cfg.seeds), out / "runs", jobs=cfg.jobs)
    title = f"{cfg.env}: {cand.replace('_', ' ')} vs float32 eager"
    report = write_report(results, out / "report", cfg.threshold, title, [(cand, "float32_eager")], cfg.steps,
                          metric="eval_return")
    # the whole curves, not only the threshold crossing: a run ending near the threshold misses it by noise
    compared = mean_over_run_comparison(results, cand, "float32_eager", "eval_return")
    (out / "report" / "mean_return_comparison.json").write_text(json.dumps(compared, indent=1))
    with (out / "report" / "results.md").open("a") as md:
        md.write(f"\n{compared['metric']}, per seed: {compared['per_seed']}\n\n- {compared['in_words']}\n")
    print((out / "report" / "results.md").read_text())
    print(report["speedups"])


if __name__ == "__main__":
    main()
