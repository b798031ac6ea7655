"""Every (arm, seed) of an experiment as a Ray task, on this machine or a cluster, with no shared disk
assumed.

A run writes under its node's own storage (`REBOOT_NODE_STORAGE`, else the driver's working directory when the
node has it, else `~/reboot-runs`); relative output paths resolve there. What the driver needs comes back as
the run's result: `eval.csv`, `done.json` and, for a run whose replay is another arm's prior, the replay
dataset's files. The driver keeps that copy under its own root (so a rerun skips finished runs, and reports
read local files) and hands it, as a Ray object, to each dependent run, which writes it out as a LeRobot
dataset on its node before it trains. Ray orders a dependent after its prior runs because their results are
its arguments.

A worker or node that dies is retried by Ray (`max_retries`); the retry resumes from the run's last checkpoint
where that node's storage survived, else it starts again. Ray serialises results between its own processes; a
cluster is one trust domain (Ray 2.61 authenticates its peers with a token, `~/.ray/auth_token`), and nothing
read from a run's folder is ever unpickled.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import socket
import sys
import threading
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

logger = logging.getLogger(__name__)

NODE_STORAGE_ENV = "REBOOT_NODE_STORAGE"
_ETA = re.compile(r"ETA \S+( min)?")
DONE = "done.json"
EVAL_CSV = "eval.csv"


def node_storage(driver_cwd: str | None = None) -> Path:
    """Where relative run paths live on the node this runs on."""
    if os.environ.get(NODE_STORAGE_ENV):
        return Path(os.environ[NODE_STORAGE_ENV])
    if driver_cwd and Path(driver_cwd).is_dir():
        return Path(driver_cwd)
    return Path.home() / "reboot-runs"


# -- folders as Ray objects ----------------------------------------------------------------------------------

@dataclass
class FolderBundle:
    """A folder's files (relative path -> bytes) with their sha256, to be written out on another node."""

    path: str  # where it lives, as the run's config names it (relative to the node storage, or absolute)
    files: dict[str, bytes]
    sha256: dict[str, str]


def pack_folder(path: Path, name: str) -> FolderBundle:
    files = {str(f.relative_to(path)): f.read_bytes() for f in sorted(path.rglob("*")) if f.is_file()}
    return FolderBundle(name, files, {k: hashlib.sha256(v).hexdigest() for k, v in files.items()})


def folder_digest(path: Path) -> dict[str, str]:
    return {str(f.relative_to(path)): hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(path.rglob("*")) if f.is_file()}


def unpack_folder(bundle: FolderBundle, dest: Path) -> bool:
    """Write `bundle` at `dest` unless the same files are already there; returns whether it wrote.

    A different folder already at `dest` is set aside beside it (renamed, never deleted). The files go to a
    temporary folder first, each checked against its sha256, then the folder is renamed into place."""
    for rel, data in bundle.files.items():
        if hashlib.sha256(data).hexdigest() != bundle.sha256[rel]:
            raise ValueError(f"{bundle.path}: {rel} does not match its sha256 (corrupted in transfer)")
    if dest.exists():
        if folder_digest(dest) == bundle.sha256:
            return False
        aside = dest.with_name(
            f"{dest.name}.set-aside-{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:6]}"
        )
        logger.warning("%s differs from the copy received; moving it to %s", dest, aside)
        dest.rename(aside)
    tmp = dest.with_name(f".{dest.name}.incoming-{uuid.uuid4().hex[:8]}")
    for rel, data in bundle.files.items():
        target = tmp / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        with open(target, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    tmp.rename(dest)
    return True


# -- one run on a node ---------------------------------------------------------------------------------------

@dataclass
class RunResult:
    """What a finished run sends back: its evaluation log, its done marker and, when a later arm needs them,
    its replay dataset and last policy (a prior, a fine-tuning start)."""

    key: tuple[str, int]
    eval_csv: bytes
    done: dict[str, Any]
    shipped: list[FolderBundle] = field(default_factory=list)


# What a run whose results a later arm uses sends along, relative to its output folder.
SHIPPED = ("replay", "checkpoints/last/policy")


def pack_outputs(out: Path) -> list[FolderBundle]:
    """The run's `SHIPPED` folders that exist, each named by its path as configs refer to it."""
    return [pack_folder((out / rel).resolve(), str(out / rel)) for rel in SHIPPED if (out / rel).is_dir()]


def _report_progress(board: Any, key: tuple[str, int], out: Path, total: int, stop: threading.Event,
                     every_s: float) -> None:
    """Post the run's last evaluation to the board until `stop` (a thread beside the training)."""
    t0 = time.time()
    while not stop.wait(every_s):
        row = _last_eval(out / EVAL_CSV)
        board.post.remote(key, {"steps": int(row.get("env_steps", 0)), "total": total,
                                "success": row.get("success_rate"), "elapsed_s": time.time() - t0,
                                "node": socket.gethostname()})


def _last_eval(path: Path) -> dict[str, float]:
    try:
        lines = path.read_text().strip().splitlines()
    except OSError:
        return {}
    if len(lines) < 2:
        return {}
    names, values = lines[0].split(","), lines[-1].split(",")
    try:
        return {k: float(v) for k, v in zip(names, values, strict=True)}
    except ValueError:  # a line being written
        return {}


def total_steps(cfg: Any) -> int:
    """The run's environment-step budget (in-hand: total_env_steps; Gymnasium: steps)."""
    return int(getattr(cfg, "total_env_steps", None) or getattr(cfg, "steps", 0))


def run_on_node(key: tuple[str, int], cfg: Any, driver_cwd: str, train_to_done: Callable[[Any], dict],
                ship_outputs: bool, board: Any, progress_every_s: float,
                *priors: list[FolderBundle] | RunResult) -> RunResult:
    """The body of a run's Ray task: the prior runs' outputs (their results, or the driver's copies) written
    out on this node, the run trained (resuming), its result. `cfg.output_dir` is relative to the node's
    storage unless absolute; the driver names every path, so the same relative path means the same run's files
    on every node."""
    os.chdir(node_storage(driver_cwd))
    for prior in priors:
        for bundle in prior.shipped if isinstance(prior, RunResult) else prior:
            if unpack_folder(bundle, Path(bundle.path)):
                logger.info("%s: %s written on %s", key, bundle.path, socket.gethostname())
    out_dir = Path(cfg.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "worker.json").write_text(json.dumps({"pid": os.getpid(), "node": socket.gethostname()}))
    stop = threading.Event()
    if board is not None:
        threading.Thread(target=_report_progress, daemon=True,
                         args=(board, key, out_dir, total_steps(cfg), stop, progress_every_s)).start()
    try:
        done = train_to_done(cfg)
    finally:
        stop.set()
    return RunResult(
        key, (out_dir / EVAL_CSV).read_bytes(), done, pack_outputs(out_dir) if ship_outputs else []
    )


def keep_on_driver(result: RunResult, out: Path) -> None:
    """The driver's copy of a run's result under its own root; nothing to do where the run wrote here
    itself."""
    here = out / DONE
    if here.exists() and json.loads(here.read_text()).get("run_id") == result.done.get("run_id"):
        return
    for bundle in result.shipped:
        unpack_folder(bundle, Path(bundle.path))
    out.mkdir(parents=True, exist_ok=True)
    for name, data in ((EVAL_CSV, result.eval_csv), (DONE, json.dumps(result.done).encode())):
        tmp = out / f".{name}.tmp"
        tmp.write_bytes(data)
        os.replace(tmp, out / name)


# -- progress a person can watch -----------------------------------------------------------------------------

class ProgressBoard:
    """Latest status per run, posted by the runs' watcher threads (a Ray actor on the driver's node)."""

    def __init__(self) -> None:
        self.status: dict[tuple[str, int], dict] = {}

    def post(self, key: tuple[str, int], status: dict) -> None:
        self.status[key] = status

    def snapshot(self) -> dict[tuple[str, int], dict]:
        return dict(self.status)


def status_line(key: tuple[str, int], state: str, status: Mapping[str, Any] | None) -> str:
    """`arm seed steps/total success ETA`, one line per run."""
    arm, seed = key
    if not status or state != "running":
        return f"{arm:>22} seed {seed:<4} {state}"
    steps, total = status["steps"], max(status["total"], 1)
    success = "-" if status.get("success") is None else f"{status['success']:.2f}"
    eta = "-" if steps <= 0 else f"{status['elapsed_s'] * (total - steps) / steps / 60:.0f} min"
    return (f"{arm:>22} seed {seed:<4} running  steps {steps}/{total}  last success {success}  ETA {eta}"
            f"  ({status.get('node', '?')})")


@dataclass
class ProgressPrinter:
    """Redraws one line per run on a terminal; piped or logged, prints a run's line only when it changed."""

    stream: Any = field(default_factory=lambda: sys.stdout)
    drawn: int = 0
    last: dict = field(default_factory=dict)

    def show(self, lines: dict[tuple[str, int], str]) -> None:
        if self.stream.isatty():
            if self.drawn:
                self.stream.write(f"\x1b[{self.drawn}F\x1b[J")
            self.stream.write("".join(line + "\n" for line in lines.values()))
            self.drawn = len(lines)
        else:
            for key, line in lines.items():
                progress = _ETA.sub("", line)  # a new line when the run moved, not each time its ETA ticks
                if self.last.get(key) != progress:
                    self.stream.write("[run] " + line.strip() + "\n")
                    self.last[key] = progress
        self.stream.flush()


# -- the driver ----------------------------------------------------------------------------------------------

@dataclass
class RaySpec:
    """How runs are placed: the cluster, the cores per run, retries. Arms may add resources (e.g. a
    node's)."""

    address: str | None = None  # None: a local Ray on this machine's cores
    jobs: int = 1  # runs at once per node: each gets (the smallest node's cores) / jobs torch threads
    threads: int | None = None  # torch threads per run when a measured schedule chose them
    max_retries: int = 3
    progress_every_s: float = 10.0


def ensure_ray(address: str | None) -> bool:
    """Connect to `address`, or start a Ray of our own on this machine's cores (never joining one that happens
    to run here); returns whether this call started or connected (and so should shut down)."""
    import ray

    if ray.is_initialized():
        return False
    if address is None:
        ray.init(address="local", num_cpus=os.cpu_count() or 1, include_dashboard=False, log_to_driver=False,
                 configure_logging=False)
    else:
        ray.init(address=address, log_to_driver=False, configure_logging=False)
    return True


def run_with_ray(runs: Sequence[tuple[Any, int, Any]], finished: set, train_to_done: Callable[[Any], dict],
                 spec: RaySpec) -> None:
    """Submit every unfinished run (arm, seed, config; in order) as a Ray task; a dependent arm's tasks get
    its prior runs' results (Ray objects) as arguments, or, for prior runs finished earlier, the driver's
    copies. Adds each run's key to `finished` as it completes, once the driver's copy is written."""
    import ray

    started = ensure_ray(spec.address)
    try:
        _run_with_ray(runs, finished, train_to_done, spec)
    finally:
        if started:
            ray.shutdown()


def _run_with_ray(runs: Sequence[tuple[Any, int, Any]], finished: set, train_to_done: Callable[[Any], dict],
                  spec: RaySpec) -> None:
    import ray

    node_cpus = int(min((n["Resources"].get("CPU", 1.0) for n in ray.nodes() if n["Alive"]), default=1.0))
    threads = spec.threads or max(1, node_cpus // max(spec.jobs, 1))
    # The OpenMP wait policy a schedule chose (loop/schedule.py) must be in a worker's environment before
    # torch loads.
    env = {k: os.environ[k] for k in ("OMP_WAIT_POLICY",) if k in os.environ}
    board = ray.remote(num_cpus=0)(ProgressBoard).remote()
    task = ray.remote(run_on_node)
    producers = {arm.after for arm, _, _ in runs if arm.after}
    keys = [(arm.name, seed) for arm, seed, _ in runs]
    out_of = {(arm.name, seed): Path(cfg.output_dir) for arm, seed, cfg in runs}
    refs: dict[tuple[str, int], Any] = {}
    pending: dict[Any, tuple[str, int]] = {}
    cwd = os.getcwd()
    for arm, seed, cfg in runs:
        key = (arm.name, seed)
        if key in finished:
            continue
        priors = [refs[dep] if dep in refs else ray.put(pack_outputs(out_of[dep]))
                  for dep in keys if arm.after and dep[0] == arm.after]
        gpus = 1.0 if str(cfg.policy.device or "cpu").startswith("cuda") else 0.0
        cfg.torch_threads = cfg.torch_threads or threads
        ref = task.options(
            num_cpus=min(cfg.torch_threads, node_cpus),
            num_gpus=gpus,
            max_retries=spec.max_retries,
            resources=dict(arm.resources or {}),
            runtime_env={"env_vars": env} if env else None,
        ).remote(key, cfg, cwd, train_to_done, arm.name in producers, board, spec.progress_every_s, *priors)
        if arm.name in producers:
            refs[key] = ref
        pending[ref] = key
    printer = ProgressPrinter()
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1, timeout=spec.progress_every_s)
        for ref in done:
            key = pending.pop(ref)
            keep_on_driver(ray.get(ref), out_of[key])
            finished.add(key)
        snapshot = ray.get(board.snapshot.remote())
        printer.show(
            {
                k: status_line(
                    k, "done" if k in finished else "running" if k in snapshot else "waiting", snapshot.get(k)
                )
                for k in keys
            }
        )
