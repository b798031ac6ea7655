"""Experiment harness for the paper's questions in sim: arms x seeds of `reboot-train` / `reboot-rl-gym` runs.

An arm is a name and a config factory `make(seed, out_dir)` returning a `RebootTrainConfig` (the in-hand loop) or
a `GymTrainConfig` (RLPD on a Gymnasium task). Each run writes its own folder and, once finished, `done.json`; both
trainers write `eval.csv` in one schema (`env_steps`, `wall_s`, metrics), which the harness gathers per arm
with each row's seed. The statistics of those rows (steps to a threshold, paired intervals and tests) are in
`reboot_lerobot.loop.statistics`, their report (curves, results.json, results.md) in
`reboot_lerobot.loop.report`.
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
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from reboot_lerobot.learner.gym_train import GymTrainConfig, train_gym
from reboot_lerobot.learner.metrics import read_eval_csv
from reboot_lerobot.learner.policy_config import (
    FastSimExperimentRLPDConfig,
    SimExperimentRLPDConfig,
    plain_rlpd_config,
)
from reboot_lerobot.loop.autonomous import train
from reboot_lerobot.loop.config import PriorSourceConfig, RebootTrainConfig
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


def _train_to_done(cfg: RunConfig) -> dict:
    """Train (an in-hand run resumes where a killed one stopped; a gym run starts over) and mark the folder done
    with the run's wall-clock and an id of its own (the driver's copy of a remote run carries the same id)."""
    out = Path(cfg.output_dir)
    t0 = time.perf_counter()
    if isinstance(cfg, GymTrainConfig):
        train_gym(cfg)
    else:
        cfg.resume = True  # continues whatever a kill left (a checkpoint, or only replay episodes); a new folder starts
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
    """What the run trained to: its last checkpoint's step count (in-hand episodes can end past the budget)."""
    steps = None if isinstance(cfg, GymTrainConfig) else _checkpoint_steps(out)
    return total_steps(cfg) if steps is None else steps


def trained_steps(out: Path) -> int | None:
    """The environment steps a finished run (`done.json`) trained: done.json's `env_steps`, or, for a run finished
    before it was recorded, its last checkpoint's step count (else its last evaluation). None: not finished."""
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
    """Finished runs whose budget is below their config's train on from their last checkpoint: each `done.json` is
    set aside (`done_at_<steps>.json`, kept). Every run is checked before any file moves, and extending is refused
    where it could not continue the same run: a Gymnasium run (it starts over), a run with no checkpoint in its
    folder here (it trained on another node), a cluster (`ray_address`: the task may land on a node without the
    checkpoint), or an arm whose replay is another arm's prior (`producers`: finished dependents would keep a
    prior that no longer matches). Returns the reopened runs."""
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
            why = "its replay is another arm's prior, and finished runs of that arm would keep the shorter prior"
        elif last_checkpoint(out) is None:
            why = "its folder here holds no checkpoint (it trained on another node)"
        elif ray_address is not None:
            why = "on a cluster the run could land on a node without its checkpoint"
        if why:
            raise ValueError(f"{out} finished at {trained} steps and cannot be extended to {wanted}: {why}. Pass a "
                             f"new output_dir, or the budget it ran ({trained})")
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
    """Train (arm, seed) runs, an arm only once the arm it comes `after` has finished; finished runs are reused.
    Returns each arm's evaluation rows with `seed`.

    `backend="ray"`: every run is a Ray task (`loop/ray_runs.py`) on a local Ray with this machine's cores, or on
    the cluster at `ray_address`; `jobs` runs share a node, each with its cores / `jobs` torch threads (unless a
    config sets them). `jobs=0` picks the schedule (one run with every core, OpenMP spinning or sleeping while it
    waits, or one 1-thread run per core) by this machine's record or a measurement (`reboot_lerobot.loop.schedule`),
    logs it and writes it to `<root>/schedule.json`: which is faster depends on the machine, its load and the
    update's numerics; `jobs=-1` measures afresh (and updates the record). `backend="inline"`: one after another
    in this process.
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
    out_of = {(arm.name, seed): root / arm.name / f"seed{seed}" for arm, seed in runs}
    made = {(arm.name, seed): arm.make(seed, out_of[arm.name, seed]) for arm, seed in runs}
    if skip_done:  # a finished run with a smaller budget trains on (a larger --steps extends a finished experiment)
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
            _train_to_done(cfg)
            finished.add((arm.name, seed))
    elif waiting:
        from reboot_lerobot.loop.ray_runs import RaySpec, run_with_ray

        configs = [(arm, seed, made[arm.name, seed]) for arm, seed in waiting]
        # a fresh Ray worker reads the OpenMP wait policy the schedule chose from its environment
        with omp_wait_policy(passive):
            run_with_ray(configs, finished, _train_to_done, RaySpec(address=ray_address, jobs=jobs, threads=threads))
    results: dict[str, list[dict[str, float]]] = {arm.name: [] for arm, _ in runs}
    for arm, seed in runs:
        # up to the budget asked for, plus the episode an in-hand evaluation due at the budget waits for
        cfg = made[arm.name, seed]
        results[arm.name] += _rows_of(out_of[arm.name, seed], seed, total_steps(cfg) + getattr(cfg, "episode_steps", 0))
    return results


def write_in_the_loop(configs: Iterable[object]) -> None:
    """One run per core leaves no core for a background dataset writer: in-hand runs that leave the choice open
    (`RebootTrainConfig.write_in_background=None`) then save each episode in their loop, faster here and with the
    same data and results (docs/rlpd.md). Gymnasium runs keep their background writer."""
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
    """(jobs, threads, OpenMP passive) for these runs, by the numerics of the first (`schedule.choose_schedule`)."""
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


@dataclass
class SimScale:
    """The knobs the sim experiments share; the CPU defaults are small, `pixels=True` is the GPU setting."""

    image_size: int = 64
    episode_steps: int = 40
    start_steps: int = 500
    eval_every: int = 500
    eval_episodes: int = 10
    pixels: bool = False  # both cameras + VICE rewards (GPU); False: object state + ground-truth reward (CPU)
    goals_root: str = "outputs/goals"  # pixel runs: <goals_root>/<task> from reboot-collect-goals
    # Every run's RLPD config (--scale.policy.batch_size, --scale.policy.device=cuda, --scale.policy.compile=true,
    # --scale.policy.bf16_matmul=true: with compile the fastest CPU setting, docs/rlpd.md); initial temperature
    # 0.01 (`SimExperimentRLPDConfig`). `image_encoder` follows `pixels` (MobileNetV3 on pixels, as the paper).
    policy: SimExperimentRLPDConfig = field(default_factory=SimExperimentRLPDConfig)
    # runs at once, each in its own process with cores / jobs torch threads; 0: the faster of one run with every core
    # and one 1-thread run per core on this machine, by its record or a measurement (`reboot_lerobot.loop.schedule`);
    # -1: measure afresh
    jobs: int = 0
    # A Ray cluster to run on ("auto" on one of its nodes, or "ray://<head>:10001"); None starts a local Ray on this
    # machine's cores.
    ray_address: str | None = None


@dataclass
class ExperimentScale(SimScale):
    """The in-hand experiment scripts' scale: 20 evaluation starts every 1000 steps (the success rate moves in steps
    of 0.05) and the fastest learner. A subclass, not a default factory, because draccus rebuilds a nested config
    from its class defaults once any of its flags is given (`--scale.jobs=1` would otherwise reset the rest)."""

    eval_every: int = 1000
    eval_episodes: int = 20
    policy: FastSimExperimentRLPDConfig = field(default_factory=FastSimExperimentRLPDConfig)


def sim_train_config(scale: SimScale, task: str, out: Path, seed: int, steps: int,
                     prior: Sequence[PriorSourceConfig] = (), fine_tune_from: str | None = None,
                     freeze_at_end: bool = True) -> RebootTrainConfig:
    """A `reboot-train` config on the sim twin with oracle resets (the in-hand learner alone)."""
    from reboot_lerobot.loop.config import LearnerConfig, ResetConfig, RewardConfig
    from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig
    from reboot_lerobot.tasks import TASK_OBJECT

    reward = (RewardConfig(type="vice", goal_root=str(Path(scale.goals_root) / task)) if scale.pixels
              else RewardConfig(type="ground_truth"))
    learner = LearnerConfig(use_images=scale.pixels, use_object_state=not scale.pixels, fine_tune_from=fine_tune_from)
    policy = plain_rlpd_config(scale.policy, image_encoder="mobilenet_v3_small" if scale.pixels else "drq")
    return RebootTrainConfig(
        task=task, robot=RebootHandSimConfig(object=TASK_OBJECT[task], image_size=scale.image_size),
        output_dir=str(out), prior=list(prior), reward=reward, reset=ResetConfig(mode="oracle"), learner=learner,
        policy=policy,
        total_env_steps=steps, episode_steps=scale.episode_steps, start_steps=scale.start_steps,
        eval_every=scale.eval_every, eval_episodes=scale.eval_episodes, seed=seed, freeze_at_end=freeze_at_end)


def replay_of(root: Path, arm: str, seed: int = 0) -> str:
    return str(Path(root) / arm / f"seed{seed}" / "replay")


def policy_of(root: Path, arm: str, seed: int = 0) -> str:
    return str(Path(root) / arm / f"seed{seed}" / "checkpoints" / "last" / "policy")


def record_scripted_in_hand_prior(cfg: RebootTrainConfig, gait, noise: float = 0.1) -> dict[str, float]:
    """`cfg`'s task run by the scripted rotation expert instead of the policy, through the real loop (resets,
    replay dataset, frozen rewards at the end), with no learning: the in-hand prior of a trained task's replay
    when the CPU cannot train one. Gaussian action noise = `noise` x each joint's half-range."""
    from reboot_lerobot.hand.constants import JOINT_LOWER, JOINT_UPPER
    from reboot_lerobot.loop.autonomous import RebootTrainer
    from reboot_lerobot.loop.episode import ENV_STATE_KEY
    from reboot_lerobot.sim.scripted import ScriptedRotate

    if not cfg.is_sim:
        raise ValueError("the scripted rotation expert reads the simulator's object pose: robot.type=reboot_hand_sim")
    cfg = replace(cfg, start_steps=cfg.total_env_steps, eval_every=cfg.total_env_steps + 1)
    expert = ScriptedRotate(gait, cfg.task)
    half = (JOINT_UPPER - JOINT_LOWER) / 2

    rng = np.random.default_rng(cfg.seed)  # the draws the trainer's own generator gave (no prior, no learning)
    steps = 0

    def act(frame: dict[str, np.ndarray], explore: bool, warm_up: bool) -> np.ndarray:
        nonlocal steps
        quat = np.asarray(frame[ENV_STATE_KEY], dtype=np.float64)[3:7]
        steps += 1
        a = expert.action(quat, steps) + rng.normal(0.0, noise, half.shape) * half
        return np.clip(a, JOINT_LOWER, JOINT_UPPER)

    t0 = time.perf_counter()
    RebootTrainer(cfg, act=act).run()
    stats = {**replay_stats(cfg.out / "replay"), "wall_s": time.perf_counter() - t0}
    (cfg.out / "done.json").write_text(json.dumps(stats))
    return stats


def scripted_prior_replay(scale: SimScale, task: str, out: Path, steps: int, noise: float, gait_file: Path,
                          seed: int = 0) -> str:
    """Record (once) `steps` transitions of the scripted rotation expert on `task` into `out` (a run folder) and
    return its replay root. The gait is searched once per object and kept in `gait_file` (a few minutes). `seed`
    draws the resets and the action noise: not one of the compared runs' seeds, or their starts repeat the prior's."""
    from reboot_lerobot.sim.scripted import RotationGait, search_rotation_gait
    from reboot_lerobot.tasks import TASK_OBJECT

    out = Path(out)
    if not (out / "done.json").exists():
        gait_file = Path(gait_file)
        if gait_file.exists():
            gait = RotationGait.from_json(json.loads(gait_file.read_text())["gait"])
        else:
            gait, search = search_rotation_gait(TASK_OBJECT[task])
            gait_file.parent.mkdir(parents=True, exist_ok=True)
            gait_file.write_text(json.dumps({"gait": gait.to_json(), "search": search}, indent=1))
            print("rotation gait:", search, flush=True)
        run = sim_train_config(scale, task, out, seed, steps)
        print(f"scripted prior on {task}:", record_scripted_in_hand_prior(run, gait, noise), flush=True)
    return str(out / "replay")


def replay_stats(root: Path) -> dict[str, float]:
    """Transitions, mean reward and the fraction of episodes that end in success, of a replay dataset."""
    import pyarrow.compute as pc

    from reboot_lerobot.data.reader import read_columns

    t = read_columns(Path(root), ["index", "next.reward", "next.success", "episode_index",
                                  "complementary_info.is_final_obs"])
    t = t.filter(pc.invert(t["complementary_info.is_final_obs"]))
    episodes = t["episode_index"].to_numpy()
    last = np.r_[episodes[1:] != episodes[:-1], True]
    return {"transitions": t.num_rows, "episodes": int(last.sum()),
            "reward_mean": float(np.mean(t["next.reward"].to_numpy())),
            "final_success_rate": float(np.mean(t["next.success"].to_numpy()[last]))}
