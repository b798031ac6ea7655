"""Experiment harness for the paper's questions in sim: arms x seeds of `reboot-train` / `reboot-rl-gym` runs.

An arm is a name and a config factory `make(seed, out_dir)` returning a `RebootTrainConfig` (the in-hand loop)
or a `GymTrainConfig` (RLPD on a Gymnasium task). Each run writes its own folder, `<root>/<arm>/seed<seed>`,
and, once finished, `done.json`; both trainers write `eval.csv` in one schema (`env_steps`, `wall_s`,
metrics), which the harness gathers per arm with each row's seed. The in-hand configs come from
`reboot_lerobot.loop.scales`; the statistics of the rows are in `reboot_lerobot.loop.statistics`, their report
in `reboot_lerobot.loop.report`.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import socket
import time
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from reboot_lerobot.learner.gym_train import GymTrainConfig, train_gym
from reboot_lerobot.learner.machine_tuning import tune_for_training
from reboot_lerobot.learner.metrics import read_eval_csv
from reboot_lerobot.loop.autonomous import train
from reboot_lerobot.loop.config import RebootTrainConfig
from reboot_lerobot.loop.policy_setup import policy_compiles
from reboot_lerobot.loop.ray_runs import total_steps
from reboot_lerobot.loop.schedule import choose_schedule, omp_wait_policy

logger = logging.getLogger(__name__)


RunConfig = RebootTrainConfig | GymTrainConfig


@dataclass
class Arm:
    name: str
    make: Callable[[int, Path], RunConfig]
    # An arm whose runs must all finish before this one starts (its replay dataset is this arm's prior).
    after: str | None = None
    # Ray resources each of its runs needs besides its threads, e.g. {"node:10.0.0.2": 0.01} to pin a node.
    resources: dict[str, float] | None = None


def grid(arms: Sequence[Arm], seeds: Sequence[int]) -> list[tuple[Arm, int]]:
    """Every arm for every seed, seed-major (a session cut short still has whole seeds of every arm)."""
    return [(arm, seed) for seed in seeds for arm in arms]


def train_to_done(cfg: RunConfig) -> dict:
    """Train (an in-hand run resumes where a killed one stopped; a gym run starts over) and mark the folder
    done with the run's wall-clock and an id of its own (the driver's copy of a remote run carries the same
    id)."""
    out = Path(cfg.output_dir)
    tune_for_training(cfg.torch_threads, cfg.policy.device, policy_compiles(cfg))
    t0 = time.perf_counter()
    if isinstance(cfg, GymTrainConfig):
        train_gym(cfg)
    else:
        # continues whatever a kill left (a checkpoint, or only replay episodes); a new folder starts
        cfg.resume = True
        train(cfg)
    done = {"wall_s": time.perf_counter() - t0, "run_id": uuid.uuid4().hex, "node": socket.gethostname(),
            "budget": total_steps(cfg), "env_steps": _steps_trained(out, cfg)}
    tmp = out / ".done.json.tmp"
    tmp.write_text(json.dumps(done))
    os.replace(tmp, out / "done.json")
    return done


def eval_rows(csv: Path, seed: int, budget: float = float("inf")) -> list[dict[str, float]]:
    """A run's evaluations up to `budget` steps, each with its `seed` (a run trained further serves a shorter
    comparison too)."""
    return [{**r, "seed": float(seed)} for r in read_eval_csv(csv) if r["env_steps"] <= budget]


def _rows_of(out: Path, seed: int, budget: float = float("inf")) -> list[dict[str, float]]:
    return eval_rows(out / "eval.csv", seed, budget)


def _checkpoint_steps(out: Path) -> int | None:
    """The step count of the run's newest complete checkpoint (None: it has none)."""
    from reboot_lerobot.loop.checkpoint import COUNTERS_FILE, last_checkpoint

    ckpt = last_checkpoint(out)
    return None if ckpt is None else int(json.loads((ckpt / COUNTERS_FILE).read_text())["env_steps"])


def _steps_trained(out: Path, cfg: RunConfig) -> int:
    """What the run trained to: its last checkpoint's step count (in-hand episodes can end past the
    budget)."""
    steps = None if isinstance(cfg, GymTrainConfig) else _checkpoint_steps(out)
    return total_steps(cfg) if steps is None else steps


def trained_steps(out: Path) -> int | None:
    """The environment steps a finished run (`done.json`) trained: done.json's `env_steps`, or, for a run
    finished before it was recorded, its last checkpoint's step count (else its last evaluation). None: not
    finished."""
    if not (out / "done.json").exists():
        return None
    done = json.loads((out / "done.json").read_text())
    if "env_steps" in done:
        return int(done["env_steps"])
    steps = _checkpoint_steps(out)
    if steps is not None:
        return steps
    rows = read_eval_csv(out / "eval.csv") if (out / "eval.csv").exists() else []
    return int(max((r["env_steps"] for r in rows), default=0))


def reopen_for_more_steps(runs: dict[tuple[str, int], tuple[Path, RunConfig]], producers: set[str],
                          ray_address: str | None = None) -> list[tuple[str, int]]:
    """Finished runs whose budget is below their config's train on from their last checkpoint: each
    `done.json` is set aside (`done_at_<steps>.json`, kept). Every run is checked before any file moves, and
    extending is refused where it could not continue the same run: a Gymnasium run (it starts over), a run
    with no checkpoint in its folder here (it trained on another node), a cluster (`ray_address`: the task may
    land on a node without the checkpoint), or an arm whose replay is another arm's prior (`producers`:
    finished dependents would keep a prior that no longer matches). Returns the reopened runs."""
    from reboot_lerobot.loop.checkpoint import last_checkpoint

    reopen = []
    for key, (out, cfg) in runs.items():
        trained, wanted = trained_steps(out), total_steps(cfg)
        if trained is None or trained >= wanted:
            continue
        why = None
        if isinstance(cfg, GymTrainConfig):
            why = "a Gymnasium run starts over when trained again"
        elif key[0] in producers:
            why = ("its replay is another arm's prior, and finished runs of that arm would keep the shorter "
                   "prior")
        elif last_checkpoint(out) is None:
            why = "its folder here holds no checkpoint (it trained on another node)"
        elif ray_address is not None:
            why = "on a cluster the run could land on a node without its checkpoint"
        if why:
            raise ValueError(f"{out} finished at {trained} steps and cannot be extended to {wanted}: {why}. "
                             f"Pass a new output_dir, or the budget it ran ({trained})")
        reopen.append((key, trained))
    for key, trained in reopen:
        out = runs[key][0]
        aside, n = out / f"done_at_{trained}.json", 1
        while aside.exists():  # extended from the same step count before (a killed extension): keep both
            aside, n = out / f"done_at_{trained}.{n}.json", n + 1
        os.replace(out / "done.json", aside)
        logger.info("%s finished at %s: training on to %d steps from its last checkpoint", out, aside.name,
                    total_steps(runs[key][1]))
    return [key for key, _ in reopen]


def run_arm(arm: Arm, seeds: Sequence[int], root: Path, skip_done: bool = True) -> list[dict[str, float]]:
    """Train every seed of an arm in this process, one after another (reusing finished runs); returns all
    evaluation rows with `seed` added. No Ray: what `reboot-demo` uses."""
    return run_arms(grid([arm], seeds), root, jobs=1, skip_done=skip_done, backend="inline")[arm.name]


def run_arms(runs: Sequence[tuple[Arm, int]], root: Path, jobs: int = 1, skip_done: bool = True,
             backend: str = "ray", ray_address: str | None = None) -> dict[str, list[dict[str, float]]]:
    """Train (arm, seed) runs, an arm only once the arm it comes `after` has finished; finished runs are
    reused. Returns each arm's evaluation rows with `seed`.

    `backend="ray"`: every run is a Ray task (`loop/ray_runs.py`) on a local Ray with this machine's cores, or
    on the cluster at `ray_address`; `jobs` runs share a node, each with its cores / `jobs` torch threads
    (unless a config sets them). `jobs=0` picks the schedule (one run with every core, OpenMP spinning or
    sleeping while it waits, or one 1-thread run per core) by this machine's record or a measurement
    (`reboot_lerobot.loop.schedule`), logs it and writes it to `<root>/schedule.json`: which is faster depends
    on the machine, its load and the update's numerics; `jobs=-1` measures afresh (and updates the record).
    `backend="inline"`: one after another in this process.
    """
    root = Path(root)
    if len({(arm.name, seed) for arm, seed in runs}) != len(runs):
        raise ValueError("runs lists the same (arm, seed) twice")
    if backend not in ("ray", "inline"):
        raise ValueError(f"backend={backend!r}: choose ray or inline")
    names = {arm.name for arm, _ in runs}
    for arm, _ in runs:
        if arm.after is not None and arm.after not in names:
            raise ValueError(f"arm {arm.name!r} comes after {arm.after!r}, which has no runs here")
    out_of = {(arm.name, seed): run_dir(root, arm.name, seed) for arm, seed in runs}
    made = {(arm.name, seed): arm.make(seed, out_of[arm.name, seed]) for arm, seed in runs}
    # a finished run with a smaller budget trains on (a larger --steps extends a finished experiment)
    if skip_done:
        reopen_for_more_steps({key: (out_of[key], cfg) for key, cfg in made.items()},
                              {arm.after for arm, _ in runs if arm.after is not None},
                              ray_address if backend == "ray" else None)
    finished = {key for key, out in out_of.items() if skip_done and (out / "done.json").exists()}
    ordered = _dependency_order(runs, out_of)
    waiting = [(arm, seed) for arm, seed in ordered if (arm.name, seed) not in finished]
    threads, passive = None, False
    if jobs <= 0:
        jobs, threads, passive = pick_schedule(waiting, out_of, root, measure=jobs < 0)
    if (backend == "inline" or ray_address is None) and min(jobs, len(waiting)) >= (os.cpu_count() or 1):
        write_in_the_loop(made.values())  # runs on this machine, one on every core
    if backend == "inline":
        for arm, seed in waiting:
            cfg = made[arm.name, seed]
            cfg.torch_threads = cfg.torch_threads or threads
            train_to_done(cfg)
            finished.add((arm.name, seed))
    elif waiting:
        from reboot_lerobot.loop.ray_runs import RaySpec, run_with_ray

        configs = [(arm, seed, made[arm.name, seed]) for arm, seed in waiting]
        # a fresh Ray worker reads the OpenMP wait policy the schedule chose from its environment
        with omp_wait_policy(passive):
            spec = RaySpec(address=ray_address, jobs=jobs, threads=threads)
            run_with_ray(configs, finished, train_to_done, spec)
    results: dict[str, list[dict[str, float]]] = {arm.name: [] for arm, _ in runs}
    for arm, seed in runs:
        # up to the budget asked for, plus the episode an in-hand evaluation due at the budget waits for
        cfg = made[arm.name, seed]
        budget = total_steps(cfg) + getattr(cfg, "episode_steps", 0)
        results[arm.name] += _rows_of(out_of[arm.name, seed], seed, budget)
    return results


def write_in_the_loop(configs: Iterable[object]) -> None:
    """One run per core leaves no core for a background dataset writer: in-hand runs that leave the choice
    open (`RebootTrainConfig.write_in_background=None`) then save each episode in their loop, faster here and
    with the same data and results (docs/rlpd.md). Gymnasium runs keep their background writer."""
    for cfg in configs:
        if isinstance(cfg, RebootTrainConfig) and cfg.write_in_background is None:
            cfg.write_in_background = False


def _dependency_order(runs: Sequence[tuple[Arm, int]], out_of: dict) -> list[tuple[Arm, int]]:
    """The order given, except that an arm goes after every run of the arm it needs."""
    ordered: list[tuple[Arm, int]] = []
    todo = list(runs)
    while todo:
        placed = {(a.name, s) for a, s in ordered}
        for i, (arm, _seed) in enumerate(todo):
            if arm.after is None or all(k in placed for k in out_of if k[0] == arm.after):
                ordered.append(todo.pop(i))
                break
        else:
            raise ValueError(f"runs wait on each other: {[(a.name, s) for a, s in todo]}")
    return ordered


def pick_schedule(waiting: Sequence[tuple[Arm, int]], out_of: dict[tuple[str, int], Path],
                  root: Path, measure: bool = False) -> tuple[int, int, bool]:
    """(jobs, threads, OpenMP passive) for these runs, by the numerics of the first
    (`schedule.choose_schedule`)."""
    if len(waiting) < 2:
        return 1, os.cpu_count() or 1, False
    arm, seed = waiting[0]
    policy = arm.make(seed, out_of[arm.name, seed]).policy
    chosen = choose_schedule(policy.compile, policy.bf16_matmul, measure=measure)
    logger.info(chosen.describe())
    print(chosen.describe(), flush=True)
    root.mkdir(parents=True, exist_ok=True)
    (root / "schedule.json").write_text(json.dumps(dataclasses.asdict(chosen), indent=2))
    return chosen.jobs, chosen.threads, chosen.omp_passive


def run_dir(root: Path, arm: str, seed: int) -> Path:
    """The folder of one (arm, seed) run under an experiment's root."""
    return Path(root) / arm / f"seed{seed}"


def replay_of(root: Path, arm: str, seed: int = 0) -> str:
    """A run's replay dataset: the prior of an arm that comes `after` it."""
    return str(run_dir(root, arm, seed) / "replay")


def policy_of(root: Path, arm: str, seed: int = 0) -> str:
    """A run's last checkpointed policy: what an arm fine-tunes from."""
    return str(run_dir(root, arm, seed) / "checkpoints" / "last" / "policy")


