#!/usr/bin/env python
"""Does a refactor change training? One small ground-truth `reboot-train` run at a base commit and on the
working tree, compared file by file: the replay's data files, eval.csv and the last checkpoint's weights.

    python scripts/check_bit_identity.py                 # base: HEAD, against the working tree
    python scripts/check_bit_identity.py --base=3d6b78d --steps=900

Why: issue 27 asks the house rebuild to be behaviour-preserving, and a test asserting "learns" cannot see a
changed random stream or a reordered update. Both runs use one torch thread and the same seed, so any
difference is the code's. The base commit is checked out into a temporary git worktree; nothing in this tree
changes. Exits 1 and names every differing file when the runs differ.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PLUGIN_DIRS = (
    "policies/lerobot_policy_rlpd",
    "policies/lerobot_policy_vice",
    "policies/lerobot_policy_resetbc",
    "plugins/lerobot_robot_reboot_hand",
    "plugins/lerobot_env_reboot_hand",
)


def train_args(out: Path, steps: int) -> list[str]:
    return [f"--output_dir={out}", "--task=three_prong_pose_a", "--robot.type=reboot_hand_sim",
            "--robot.image_size=32", "--reward.type=ground_truth", "--reset.mode=oracle",
            "--learner.use_images=false", "--learner.use_object_state=true", "--policy.batch_size=32",
            f"--total_env_steps={steps}", "--episode_steps=30", f"--start_steps={steps // 3}",
            f"--eval_every={steps // 2}", "--eval_episodes=2", "--checkpoint_every_episodes=5",
            "--tensorboard=false", "--seed=3"]


def run(tree: Path, out: Path, steps: int) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1",
           "PYTHONPATH": os.pathsep.join([str(tree), *(str(tree / d) for d in PLUGIN_DIRS)])}
    cmd = [sys.executable, "-m", "reboot_lerobot.cli.train", *train_args(out, steps), "--torch_threads=1"]
    print(f"training in {tree} -> {out}", flush=True)
    subprocess.run(cmd, cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)


def _table_digest(path: Path) -> str:
    """The parquet file's rows, not its bytes (the writer's file metadata differs from run to run)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(path).replace_schema_metadata(None)
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, table.schema) as writer:
        writer.write_table(table)
    return hashlib.sha256(sink.getvalue().to_pybytes()).hexdigest()


def _eval_digest(path: Path) -> str:
    """eval.csv without its wall-clock column."""
    import csv

    with path.open() as f:
        rows = [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(f)]
    return hashlib.sha256(repr(rows).encode()).hexdigest()


def digests(out: Path) -> dict[str, str]:
    """What training decides: the replay's rows, the evaluation rows, the newest checkpoint's weights."""
    found = {
        str(f.relative_to(out)): _table_digest(f)
        for f in sorted((out / "replay" / "data").rglob("*.parquet"))
    }
    if (out / "eval.csv").exists():
        found["eval.csv"] = _eval_digest(out / "eval.csv")
    checkpoints = sorted((out / "checkpoints").glob("[0-9]*/policy/model.safetensors"))
    if checkpoints:
        found[str(checkpoints[-1].relative_to(out))] = hashlib.sha256(
            checkpoints[-1].read_bytes()
        ).hexdigest()
    return found


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", default="HEAD", help="commit to compare the working tree against")
    parser.add_argument("--steps", type=int, default=600, help="environment steps of each run")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bit_identity_") as tmp:
        tmp = Path(tmp)
        base_tree = tmp / "base"
        subprocess.run(
            ["git", "worktree", "add", "-q", "--detach", str(base_tree), args.base], cwd=REPO, check=True
        )
        try:
            run(base_tree, tmp / "run_base", args.steps)
            run(REPO, tmp / "run_tree", args.steps)
            base, tree = digests(tmp / "run_base"), digests(tmp / "run_tree")
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base_tree)], cwd=REPO, check=False)
    differ = sorted(k for k in base.keys() | tree.keys() if base.get(k) != tree.get(k))
    print(f"{len(base)} files at {args.base}, {len(tree)} in the working tree; "
          f"{'identical' if not differ else 'DIFFERENT: ' + ', '.join(differ)}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
