#!/usr/bin/env python
"""Benchmark: what checking every sealed file's sha256 costs when a dataset is opened (writer open, resume).

Times `checksums.mismatched` (the check every open runs) and `record_new` (a first open of a dataset written
before checksums) on a replay dataset, and scales the check to the paper's replay size from this dataset's
bytes per transition.

    python scripts/bench_checksums.py --root outputs/train/pose_a/replay [--transitions 168000]

The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from reboot_lerobot.data import checksums


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--root", required=True, help="a LeRobot replay dataset written by this toolkit")
    p.add_argument(
        "--transitions", type=int, default=168_000, help="the size to scale to (the paper's Pose A)"
    )
    args = p.parse_args()
    src = Path(args.root)
    info = json.loads((src / "meta" / "info.json").read_text())
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "copy"
        shutil.copytree(src, root)  # the original stays untouched
        (root / checksums.MANIFEST).unlink(missing_ok=True)
        files = checksums.sealed_files(root)
        size = sum(f.stat().st_size for f in files)
        t0 = time.perf_counter()
        checksums.record_new(root)
        record_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        bad = checksums.mismatched(root)
        check_s = time.perf_counter() - t0
    frames = int(info["total_frames"])
    per_frame = size / max(frames, 1)
    result = {
        "cpu": next(
            (
                ln.split(":", 1)[1].strip()
                for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("model name")
            ),
            "unknown",
        ),
        "load": os.getloadavg()[0],
        "files": len(files),
        "megabytes": round(size / 1e6, 1),
        "frames": frames,
        "bytes_per_frame": round(per_frame),
        "record_s": round(record_s, 3),
        "check_s": round(check_s, 3),
        "sha256_mb_per_s": round(size / 1e6 / max(check_s, 1e-9), 1),
        "mismatched": len(bad),
        "projected_transitions": args.transitions,
        "projected_check_s": round(args.transitions * per_frame / max(size / max(check_s, 1e-9), 1), 1),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
