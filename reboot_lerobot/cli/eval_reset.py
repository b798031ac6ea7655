"""`reboot-eval-reset`: success rates of the reset policies and of their 80/20 mixture, per object, in sim.

    reboot-eval-reset --multi_object=outputs/reset_policies/multi_object \
        --single_object=outputs/reset_policies/single_object_three_prong --single_object_for=three_prong

prints the table beside the paper's (3-prong 0.608, T-pipe 0.667, football 0.367) and writes
`<output_dir>/eval_reset.json` and `<output_dir>/resets.gif` (a few mixture resets, overhead | palm camera).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np

from reboot_lerobot.checks import check_fields
from reboot_lerobot.cli.entry import run_cli
from reboot_lerobot.data.schemas import IMAGE_PREFIX
from reboot_lerobot.hand.config_reboot_hand import check_image_size
from reboot_lerobot.sim.simulator import OBJECTS


@dataclass
class EvalResetConfig:
    # lerobot-train output (or pretrained_model dir) of the all-objects policy
    multi_object: Path | None = None
    single_object: Path | None = None  # ... of the current-object policy
    single_object_for: str | None = None  # which object the single-object policy was trained on
    objects: list[str] = field(default_factory=lambda: list(OBJECTS))
    include_expert: bool = True  # also evaluate the scripted expert (the demonstrator) for reference
    trials: int = 20
    max_steps: int = 80
    p_multi: float = 0.8
    seed: int = 0
    device: str = "cpu"
    output_dir: Path = Path("outputs/reset_eval")
    gif_resets: int = 3
    image_size: int | None = None  # None = what the policies were trained on (64 without a policy)

    def __post_init__(self) -> None:
        bad = [o for o in self.objects if o not in OBJECTS]
        if bad:
            raise ValueError(f"objects {bad} are unknown; choose from {OBJECTS}")
        if self.single_object is not None and self.single_object_for not in OBJECTS:
            raise ValueError(
                "--single_object_for must name the object the single-object policy was trained on "
                f"(one of {OBJECTS})"
            )
        if self.multi_object is None and not self.include_expert:
            raise ValueError(
                "nothing to evaluate: give --multi_object (and --single_object) or include_expert"
            )
        check_fields(self, trials=">=1", max_steps=">=1", p_multi="[0,1]", seed=">=0", gif_resets=">=0",
                     image_size=">=1?")
        if self.image_size is not None:
            check_image_size(self.image_size)


def _image_size(policy, default: int) -> int:
    for k, ft in policy.config.input_features.items():
        if k.startswith(IMAGE_PREFIX):
            return int(ft.shape[-1])
    return default


def run(cfg: EvalResetConfig) -> dict:
    import imageio.v2 as imageio

    from reboot_lerobot.reset.evaluate import (
        PAPER_RESET_SUCCESS,
        evaluate_policy,
        format_table,
        mixture_of,
        single,
    )
    from reboot_lerobot.reset.policy import load_reset_policy
    from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig
    from reboot_lerobot.sim.reboot_hand_sim import RebootHandSim
    from reboot_lerobot.teleop.scripted_expert import ScriptedPickupPolicy

    multi = load_reset_policy(cfg.multi_object, cfg.device) if cfg.multi_object else None
    one = load_reset_policy(cfg.single_object, cfg.device) if cfg.single_object else None
    size = cfg.image_size or (_image_size(multi, 64) if multi else 64)
    cfg.output_dir.mkdir(parents=True, exist_ok=True)
    results: dict = {}
    gif_frames: list[np.ndarray] = []
    gif_trials = [0]
    for obj in cfg.objects:
        robot = RebootHandSim(RebootHandSimConfig(object=obj, start="table", image_size=size, seed=cfg.seed))
        robot.connect()
        runs: list[tuple[str, object]] = []
        if cfg.include_expert:
            runs.append(("scripted_expert", single(ScriptedPickupPolicy(robot))))
        if multi is not None:
            runs.append(("multi_object", single(multi)))
        if one is not None and obj == cfg.single_object_for:
            runs.append(("single_object", single(one)))
            runs.append(("mixture_80_20", mixture_of(multi, one, cfg.p_multi, cfg.seed)))
        headline = runs[-1][0]  # the GIF shows the mixture where there is one, else the last policy
        shown = {"n": 0}

        def keep(trial: int, o: dict, shown=shown) -> None:
            if trial < max(0, cfg.gif_resets - gif_trials[0]):
                gif_frames.append(np.concatenate([o["overhead"], o["palm"]], axis=1))
                shown["n"] = max(shown["n"], trial + 1)

        per: dict = {}
        for name, make in runs:
            per[name] = evaluate_policy(robot, make, cfg.trials, cfg.max_steps, cfg.seed,
                                        record=keep if name == headline else None, progress=f"{obj}: {name}")
        gif_trials[0] += shown["n"]
        robot.disconnect()
        results[obj] = per
    table = format_table(results)
    print(table)
    out = {"trials": cfg.trials, "max_steps": cfg.max_steps, "p_multi": cfg.p_multi, "image_size": size,
           "paper": PAPER_RESET_SUCCESS,
           "results": {o: {p: {"rate": r.rate, "successes": r.successes, "trials": r.trials,
                               "mean_steps": float(np.mean(r.steps)) if r.steps else None,
                               **({"picks": {k: r.picks.count(k) for k in set(r.picks)}}
                                  if p == "mixture_80_20" else {})}
                           for p, r in per.items()} for o, per in results.items()}}
    (cfg.output_dir / "eval_reset.json").write_text(json.dumps(out, indent=2))
    (cfg.output_dir / "eval_reset.txt").write_text(table + "\n")
    if gif_frames:
        imageio.mimsave(cfg.output_dir / "resets.gif", gif_frames, duration=0.1, loop=0)
    return out


def main() -> None:
    from reboot_lerobot.data.writer_lock import acquire

    def body() -> dict:
        cfg = draccus.parse(EvalResetConfig)
        with acquire(cfg.output_dir, flag="--output_dir"):  # one writer per output folder
            return run(cfg)

    logging.basicConfig(level=logging.INFO)
    run_cli(body)


if __name__ == "__main__":
    main()
