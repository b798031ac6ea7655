"""Success rates of the simulator's scripted behaviours on the installed MuJoCo release, over many seeds.

Per object: the scripted pick-up (reset success), the hand-over given a pick-up, holding still under random
finger motion, and (3-prong) a hand-written rotation gait. Run it once per MuJoCo release to compare releases;
the committed figures are in docs/results/sim_engine/ and docs/simulator.md ("Engine releases"). Writes
<output_dir>/mujoco-<version>.json and environment-mujoco-<version>.json; the last line printed is the JSON.

    python scripts/measure_sim_engine.py [--reset-seeds 50] [--output_dir docs/results/sim_engine]
    # another release, in front of the same venv:
    pip install --target /tmp/mj401 --no-deps mujoco==4.0.1 mujoco-core==4.0.1 mujoco-studio==4.0.1 \
        mujoco-studio-wasm==4.0.1 && PYTHONPATH=/tmp/mj401 python scripts/measure_sim_engine.py
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

import reboot_lerobot  # noqa: F401  (headless GL defaults before mujoco loads)
from reboot_lerobot.provenance import environment_record
from reboot_lerobot.sim.objects import OBJECTS
from reboot_lerobot.sim.simulator import JOINT_LOWER, JOINT_UPPER, HandSimulator
from reboot_lerobot.tasks import EVAL_SEED_BASE
from reboot_lerobot.teleop.scripted_rates import measure


def frame_fingerprint() -> dict:
    """Both cameras at one fixed in-palm start: whether a release renders the same pixels (VICE sees
    these)."""
    sim = HandSimulator("three_prong", render=True, image_size=64, seed=0)
    try:
        sim.reset_in_palm(np.random.default_rng(0), yaw=0.3)
        frames = sim.render_all()
    finally:
        sim.close()
    return {name: {"sha256_16": hashlib.sha256(np.ascontiguousarray(f).tobytes()).hexdigest()[:16],
                   "mean": round(float(f.mean()), 3)} for name, f in sorted(frames.items())}


def trajectory_fingerprint(steps: int = 300) -> dict:
    """Every object after `steps` uniformly random finger targets from one in-palm start: whether two releases
    give the same trajectory bit for bit (then a learning run reproduces across them), or only the same
    rates."""
    out = {}
    for name in OBJECTS:
        sim = HandSimulator(name, render=False, seed=0)
        try:
            rng = np.random.default_rng(1)
            sim.reset_in_palm(np.random.default_rng(EVAL_SEED_BASE))  # the first evaluation start
            for _ in range(steps):
                sim.set_joint_targets(rng.uniform(JOINT_LOWER, JOINT_UPPER))
                sim.step()
            out[name] = {"qpos_sha256_16": hashlib.sha256(sim.data.qpos.tobytes()).hexdigest()[:16],
                         "object_quat_w": round(float(sim.object_pose()[1][0]), 6)}
        finally:
            sim.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reset-seeds", type=int, default=50)
    ap.add_argument("--gait-seeds", type=int, default=20)
    ap.add_argument("--motion-seeds", type=int, default=20)
    ap.add_argument("--native-ccd", action="store_true",
                    help="use MuJoCo's native convex collider instead of the model's libccd setting")
    ap.add_argument(
        "--fingerprint-only",
        action="store_true",
        help="only the 300-step trajectory fingerprint (seconds), into trajectory-mujoco-<version>.json",
    )
    ap.add_argument("--output_dir", type=Path, default=Path("outputs/sim_engine"))
    args = ap.parse_args()
    if min(args.reset_seeds, args.gait_seeds, args.motion_seeds) < 1:
        ap.error("--reset-seeds, --gait-seeds and --motion-seeds must be >= 1")
    env = environment_record()  # the commit this measurement starts on
    if args.fingerprint_only:
        fp = {"mujoco": mujoco.__version__, "steps": 300, "commit": env["commit"], "dirty": env["dirty"],
              "cpu": env["cpu"]["model"], "objects": trajectory_fingerprint()}
        args.output_dir.mkdir(parents=True, exist_ok=True)
        (args.output_dir / f"trajectory-mujoco-{mujoco.__version__}.json").write_text(
            json.dumps(fp, indent=2) + "\n"
        )
        print(json.dumps(fp))
        return
    t0, rows = time.time(), []
    for name in tqdm(OBJECTS, desc=f"mujoco {mujoco.__version__}"):
        rows.append(measure(name, args.reset_seeds, args.gait_seeds, args.motion_seeds, args.native_ccd))
    frame = frame_fingerprint()
    tag = f"mujoco-{mujoco.__version__}" + ("-native-ccd" if args.native_ccd else "")
    out = {
        "mujoco": mujoco.__version__,
        "collider": "native CCD" if args.native_ccd else "libccd",
        "cpu": env["cpu"]["model"],
        "commit": env["commit"],
        "wall_s": round(time.time() - t0, 1),
        "frame": frame,
        "objects": rows,
    }
    args.output_dir.mkdir(parents=True, exist_ok=True)
    (args.output_dir / f"{tag}.json").write_text(json.dumps(out, indent=2) + "\n")
    (args.output_dir / f"environment-{tag}.json").write_text(json.dumps(env, indent=2) + "\n")
    for r in rows:
        g = r.get("gait")
        print(f"{r['object']:12s} pick-up {r['reset']['picked_up']}/{r['reset']['episodes']}  "
              f"hand-over {r['reset']['in_palm']}/{r['reset']['picked_up']}  "
              f"random-motion drops {r['random_motion']['drops']}/{r['random_motion']['starts']}"
              + (f"  gait |turn|>15deg {g['turned_over_15deg']}/{g['starts']}" if g else ""))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
