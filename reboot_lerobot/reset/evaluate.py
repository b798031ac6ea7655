"""Evaluating reset policies in sim: success rate per policy and for the 80/20 mixture, per object.

Success is the paper's: after the pick-up, the object is lifted and held ready to manipulate
(`HandSimulator.ready_to_manipulate()`). Every policy sees the same seeded table placements.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from reboot_lerobot.reset.mixture import ResetMixture, ResetPolicy, ResetRunner

# The paper's table "Success Rate of Reset Policies" (real robot, the mixture in use during training).
PAPER_RESET_SUCCESS = {"three_prong": 0.608, "t_pipe": 0.667, "football": 0.367}


@dataclass
class EvalResult:
    successes: int = 0
    trials: int = 0
    steps: list[int] = field(default_factory=list)
    picks: list[str] = field(default_factory=list)

    @property
    def rate(self) -> float:
        return self.successes / self.trials if self.trials else float("nan")


def evaluate_policy(robot: Any, make_mixture: Callable[[], ResetMixture], trials: int, max_steps: int,
                    seed: int = 0, record: Callable[[int, dict], None] | None = None,
                    progress: str | None = None) -> EvalResult:
    """One attempt per trial from seeded table placements; `record(trial, obs)` receives every observation."""
    from reboot_lerobot.progress import progress_bar

    sim = robot.simulator
    res = EvalResult()
    mixture = make_mixture()
    for i in progress_bar(
        range(trials), desc=progress or "reset eval", unit="reset", disable=progress is None
    ):
        def place(r, i=i) -> None:
            # reset policies send all 19 targets each step
            sim.reset_on_table(np.random.default_rng(seed + i))

        after = (lambda obs, i=i: record(i, obs)) if record is not None else None
        runner = ResetRunner(robot, mixture, is_ready=sim.ready_to_manipulate, max_steps=max_steps,
                             max_attempts=1, before_attempt=place, after_step=after)
        out = runner.run()
        res.trials += 1
        res.successes += int(out.success)
        res.steps.append(out.steps)
        res.picks.extend(out.policies)
    return res


def single(policy: ResetPolicy) -> Callable[[], ResetMixture]:
    return lambda: ResetMixture(policy, None, p_multi=1.0)


def mixture_of(multi: ResetPolicy, one: ResetPolicy, p_multi: float, seed: int) -> Callable[[], ResetMixture]:
    return lambda: ResetMixture(multi, one, p_multi=p_multi, seed=seed)


def format_table(results: dict[str, dict[str, EvalResult]]) -> str:
    """Rows = policies, columns = objects, with the paper's row last."""
    objs = list(results)
    pols: list[str] = []
    for per in results.values():
        pols += [p for p in per if p not in pols]
    head = f"{'policy':<16}" + "".join(f"{o:>14}" for o in objs)
    lines = [head, "-" * len(head)]
    for p in pols:
        cells = []
        for o in objs:
            r = results[o].get(p)
            cells.append(f"{r.rate:>8.3f} ({r.successes}/{r.trials})" if r else f"{'-':>14}")
        lines.append(f"{p:<16}" + "".join(f"{c:>14}" for c in cells))
    lines.append(
        f"{'paper (real)':<16}" + "".join(f"{PAPER_RESET_SUCCESS.get(o, float('nan')):>14.3f}" for o in objs)
    )
    return "\n".join(lines)
