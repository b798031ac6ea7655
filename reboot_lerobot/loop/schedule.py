"""How several training runs share one machine: one after another with every core, or side by side with a core
share each, whichever gives more environment steps per second on this machine.

Neither is right everywhere: on two idle cores two 1-thread float32 runs beat one 2-thread run, while a
compiled bf16 update is memory-bound and two of them side by side can each run at a third of one alone. So the
harness measures it (`measure_schedules`: the in-hand state-based experiment's loop, one env step and one RLPD
update per step, in fresh processes, the schedules taking turns once all are compiled) or reads a per-machine
record of an earlier measurement (`choose_schedule`), and logs which it picked.
"""

from __future__ import annotations

import contextlib
import json
import logging
import multiprocessing as mp
import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

from reboot_lerobot.provenance import cpu_description

logger = logging.getLogger(__name__)

DEFAULT_RECORD = (
    Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "reboot_lerobot" / "schedules.json"
)


@dataclass
class Schedule:
    """`jobs` runs at once with `threads` torch threads each, OpenMP threads sleeping while they wait when
    `omp_passive` (OMP_WAIT_POLICY=PASSIVE); `rates` holds each schedule's aggregate env steps/s."""

    jobs: int
    threads: int
    rates: dict[str, float]
    source: str  # "measured" or "record <path>"
    machine: str
    omp_passive: bool = False

    def describe(self) -> str:
        how = "one run at a time" if self.jobs == 1 else f"{self.jobs} runs side by side"
        wait = ", OMP_WAIT_POLICY=PASSIVE" if self.omp_passive else ""
        figures = ", ".join(f"{k}: {v:.2f}" for k, v in self.rates.items())
        return (
            f"schedule: {how}, {self.threads} torch thread(s) each{wait} ({self.source}; env steps/s "
            f"{figures})"
        )


def schedule_name(jobs: int, threads: int, passive: bool = False) -> str:
    """'2x1': two runs of one thread; '1x2-passive': one run of two threads whose idle OpenMP threads sleep
    (on cores other jobs keep busy, spinning threads wait for a partner that is not running)."""
    return f"{jobs}x{threads}" + ("-passive" if passive else "")


def parse_name(name: str) -> tuple[int, int, bool]:
    shape, _, wait = name.partition("-")
    jobs, threads = shape.split("x")
    return int(jobs), int(threads), wait == "passive"


def machine_kind(compile_: bool, bf16: bool) -> str:
    """What the best schedule depends on: the CPU model, its core count, torch and the update's numerics."""
    import torch

    model = cpu_description()["model"]
    kind = f"{model} | {os.cpu_count()} cores | torch {torch.__version__} | compile={compile_} bf16={bf16}"
    # compiled records from before `pin_inductor_cpu_threads` timed side-by-side runs on stale cached kernels
    return kind + " | threads pinned" if compile_ else kind


def _experiment_loop(compile_: bool, bf16: bool):
    """The state-based in-hand experiment's learner (19 joint/wrist + 13 object state, 16-D action, batch 256,
    UTD 4, 50/50 prior/online) on synthetic buffers, and a function doing one environment step (policy
    sample + 10 Hz control step of the simulated hand) followed by one update, as `reboot-train` does per
    step."""
    import numpy as np
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy

    from reboot_lerobot.learner.buffer import MixedSampler, ReplayBuffer
    from reboot_lerobot.learner.rlpd import RLPDLearner
    from reboot_lerobot.loop.config import LearnerConfig
    from reboot_lerobot.loop.policy_setup import policy_input_features
    from reboot_lerobot.sim.simulator import JOINT_LOWER, JOINT_UPPER, HandSimulator

    # the state experiments' features, as the loop builds them
    feats = policy_input_features(LearnerConfig(use_images=False, use_object_state=True), image_size=64)
    cfg = RLPDConfig(input_features=feats,
                     output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(16,))},
                     action_low=[float(x) for x in JOINT_LOWER], action_high=[float(x) for x in JOINT_UPPER],
                     init_temperature=0.01, reward_floor=-np.pi, compile=compile_, bf16_matmul=bf16)
    policy = RLPDPolicy(cfg)
    learner = RLPDLearner(policy, seed=0)
    rng = np.random.default_rng(0)
    buffers = []
    for _ in range(2):
        buf = ReplayBuffer.from_features(2000, feats, 16)
        n = 2000
        obs = {k: rng.normal(size=(n + 1, *f.shape)).astype(np.float32) for k, f in feats.items()}
        buf.add_episode(obs, rng.uniform(JOINT_LOWER, JOINT_UPPER, (n, 16)), rng.normal(size=n),
                        np.zeros(n, bool), np.arange(n) == n - 1)
        buffers.append(buf)
    sampler = MixedSampler(*buffers, prior_fraction=0.5)
    sim = HandSimulator()
    sim.reset_in_palm(rng)
    generator = torch.Generator().manual_seed(0)

    def step() -> None:
        obs = {"observation.state": torch.from_numpy(sim.agent_pos())[None],
               "observation.environment_state": torch.from_numpy(sim.object_state())[None]}
        sim.set_joint_targets(policy.sample_action(obs, generator)[0].numpy())
        sim.step()
        if sim.object_dropped():
            sim.reset_in_palm(rng)
        learner.update(sampler.sample(cfg.batch_size * cfg.utd_ratio, rng, minibatches=cfg.utd_ratio))

    return step


def _worker(threads: int, compile_: bool, bf16: bool, conn) -> None:
    """One process of a schedule: build and warm up (compile), then on each request run the loop for that many
    seconds and answer its env steps/s; None ends it."""
    from reboot_lerobot.learner.machine_tuning import tune_for_training

    tune_for_training(threads, "cpu", compile_)  # as the harness tunes each run's process
    step = _experiment_loop(compile_, bf16)
    for _ in range(3):
        step()
    conn.send("ready")
    while (seconds := conn.recv()) is not None:
        t0, count = time.perf_counter(), 0
        while time.perf_counter() - t0 < seconds:
            step()
            count += 1
        conn.send(count / (time.perf_counter() - t0))


def candidate_schedules(cores: int | None = None) -> list[tuple[int, int, bool]]:
    """(jobs, threads, passive): one run with every core (OpenMP spinning or sleeping while it waits), and
    every core its own single-threaded run."""
    cores = cores or os.cpu_count() or 1
    return [(1, 1, False)] if cores == 1 else [(1, cores, False), (1, cores, True), (cores, 1, False)]


def measure_schedules(seconds: float = 20.0, compile_: bool = False, bf16: bool = False,
                      cores: int | None = None, rounds: int = 4) -> dict[str, float]:
    """Aggregate env steps/s of each candidate schedule. Every process of every schedule is started and warmed
    up first; then the schedules take turns (`rounds` slots of seconds / rounds each, one schedule's processes
    running together while the others wait), and each figure is the median over its slots, so load from other
    jobs falls on all schedules alike."""
    ctx = mp.get_context("spawn")
    groups: dict[str, list] = {}
    procs = []
    for jobs, threads, passive in candidate_schedules(cores):
        name = schedule_name(jobs, threads, passive)
        groups[name] = []
        for _ in range(jobs):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(threads, compile_, bf16, child), daemon=True)
            with omp_wait_policy(passive):  # read once by OpenMP when the child loads torch
                proc.start()
            procs.append(proc)
            groups[name].append(parent)
    try:
        for conns in groups.values():
            for c in conns:
                if not c.poll(1800) or c.recv() != "ready":
                    raise RuntimeError("a schedule probe process did not start (see its traceback above)")
        rates: dict[str, list[float]] = {name: [] for name in groups}
        for _ in range(rounds):
            for name, conns in groups.items():
                for c in conns:
                    c.send(seconds / rounds)
                rates[name].append(sum(c.recv() for c in conns))
    finally:
        stop_workers([c for conns in groups.values() for c in conns], procs)
    return {name: statistics.median(v) for name, v in rates.items()}


def stop_workers(conns: list, procs: list) -> None:
    """Ask every probe process to end (a dead one's pipe is already closed), then reap them."""
    for c in conns:
        try:
            c.send(None)
        except (BrokenPipeError, OSError):
            pass
    for p in procs:
        p.join(timeout=60)
        if p.is_alive():
            p.terminate()


@contextlib.contextmanager
def omp_wait_policy(passive: bool):
    """OMP_WAIT_POLICY=PASSIVE in the environment of processes started inside (nothing when not `passive`)."""
    old = os.environ.get("OMP_WAIT_POLICY")
    if passive:
        os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    try:
        yield
    finally:
        if passive:
            if old is None:
                os.environ.pop("OMP_WAIT_POLICY", None)
            else:
                os.environ["OMP_WAIT_POLICY"] = old


def best_of(rates: dict[str, float]) -> tuple[int, int, bool]:
    return parse_name(max(rates, key=rates.get))


def choose_schedule(compile_: bool, bf16: bool, record: Path | None = DEFAULT_RECORD, measure: bool = False,
                    seconds: float = 20.0) -> Schedule:
    """This machine's record for these numerics if there is one (and `measure` is off), else a fresh
    measurement, which is then recorded. `record=None` neither reads nor writes a record."""
    kind = machine_kind(compile_, bf16)
    records = _read(record)
    if not measure and kind in records:
        rates, source = records[kind]["rates"], f"record {record}"
    else:
        logger.info("measuring the run schedules on this machine (%s), about a minute or two each", kind)
        rates, source = measure_schedules(seconds, compile_, bf16), "measured"
        if record is not None:
            records[kind] = {"rates": rates, "measured_at": time.strftime("%Y-%m-%d %H:%M:%S"),
                             "load_average": list(os.getloadavg())}
            record.parent.mkdir(parents=True, exist_ok=True)
            record.write_text(json.dumps(records, indent=2))
    jobs, threads, passive = best_of(rates)
    return Schedule(jobs, threads, rates, source, kind, passive)


def _read(record: Path | None) -> dict:
    if record is None or not record.exists():
        return {}
    try:
        return json.loads(record.read_text())
    except json.JSONDecodeError:
        logger.warning("ignoring unreadable schedule record %s", record)
        return {}


__all__ = ["Schedule", "choose_schedule", "measure_schedules"]
