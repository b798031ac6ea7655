"""Which numerics the experiments' learner runs fastest with on this machine: float32 eager, compiled float32,
or compiled with bfloat16 matmuls.

Why measured rather than fixed: on a CPU with AMX the compiled bf16 update is the fastest (docs/rlpd.md), but
on one without AVX512-BF16 a bf16 matmul is emulated: `torch.bmm` gave 0.5 GFLOP/s in bf16 against 17 in
float32 on an AMD EPYC with AVX2 only (one thread, 2026-12-19), so the same default would run an experiment
dozens of times slower. Like the run schedule (`schedule.py`), the choice is measured once per machine kind on
the in-hand experiment's loop (one env step and one UTD-4 update per step), recorded, and logged.
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

from reboot_lerobot.loop.schedule import DEFAULT_RECORD, _read, _worker, stop_workers
from reboot_lerobot.provenance import cpu_description

logger = logging.getLogger(__name__)

NUMERICS_RECORD = DEFAULT_RECORD.with_name("numerics.json")
# name -> (torch.compile, bf16 matmuls)
CANDIDATES: dict[str, tuple[bool, bool]] = {
    "float32_eager": (False, False),
    "float32_compiled": (True, False),
    "bf16_compiled": (True, True),
}


@dataclass
class Numerics:
    name: str
    compile: bool
    bf16_matmul: bool
    rates: dict[str, float]  # env steps/s of each candidate, one thread
    source: str  # "measured", "record <path>" or "no bf16 hardware: ..."


def has_bf16_hardware() -> bool:
    flags = set(cpu_description()["flags"])
    return bool(flags & {"avx512_bf16", "amx_bf16"})


def candidates() -> dict[str, tuple[bool, bool]]:
    """Without bf16 instructions the bf16 candidate is left out unmeasured: it cannot win and costs
    minutes."""
    return {k: v for k, v in CANDIDATES.items() if has_bf16_hardware() or not v[1]}


def measure_numerics(seconds: float = 20.0, rounds: int = 4) -> dict[str, float]:
    """One-thread env steps/s of each candidate: every process is started and warmed up (compiled) first, then
    they take turns in `rounds` slots, and each figure is the median of its slots, so other load falls on
    all."""
    ctx = mp.get_context("spawn")
    conns, procs = {}, []
    for name, (compile_, bf16) in candidates().items():
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_worker, args=(1, compile_, bf16, child), daemon=True)
        proc.start()
        procs.append(proc)
        conns[name] = parent
    try:
        for c in conns.values():
            if not c.poll(1800) or c.recv() != "ready":
                raise RuntimeError("a numerics probe process did not start (see its traceback above)")
        rates: dict[str, list[float]] = {name: [] for name in conns}
        for _ in range(rounds):
            for name, c in conns.items():
                c.send(seconds / rounds)
                rates[name].append(c.recv())
    finally:
        stop_workers(list(conns.values()), procs)
    return {name: statistics.median(v) for name, v in rates.items()}


def machine_key() -> str:
    import torch

    cpu = cpu_description()
    return f"{cpu['model']} | {','.join(cpu['flags'])} | torch {torch.__version__}"


def choose_numerics(
    record: Path | None = NUMERICS_RECORD, measure: bool = False, seconds: float = 20.0
) -> Numerics:
    """This machine kind's record if there is one (and `measure` is off), else a fresh measurement
    (recorded)."""
    key, records = machine_key(), _read(record)
    if not measure and key in records:
        rates, source = records[key]["rates"], f"record {record}"
    else:
        logger.info("measuring the learner's numerics on this machine (%s): a few minutes, once", key)
        rates, source = measure_numerics(seconds), "measured"
        if record is not None:
            records[key] = {"rates": rates, "measured_at": time.strftime("%Y-%m-%d %H:%M:%S"),
                            "load_average": list(os.getloadavg())}
            record.parent.mkdir(parents=True, exist_ok=True)
            record.write_text(json.dumps(records, indent=2))
    name = max(rates, key=rates.get)
    compile_, bf16 = CANDIDATES[name]
    logger.info("numerics: %s (%s; env steps/s %s)", name, source, rates)
    return Numerics(name, compile_, bf16, rates, source)
