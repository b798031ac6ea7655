"""Data-layer figures: write and read frames/s with two 128x128 cameras, prior loading of 60k transitions, disk
bytes per transition (image vs video storage). Last line: one JSON object.

    .venv/bin/python scripts/bench_data.py [--frames 400] [--prior 60000] [--out /tmp/bench_data]

Frames are real simulator renders (RebootHandSim, random finger motion) cycled through the writer. The 60k-row
prior dataset is made by replicating one recorded data file with fresh indices (PNG bytes and parquet layout
as written by EpisodeWriter), since writing 60k frames through LeRobot would take ~10 minutes on two cores.
"""  # noqa: E501

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
_tmp_home = tempfile.mkdtemp(prefix="bench-data-hf-")
os.environ.setdefault("HF_HOME", _tmp_home)
os.environ.setdefault("HF_LEROBOT_HOME", str(Path(_tmp_home) / "lerobot"))

import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

import reboot_lerobot  # noqa: E402,F401  (headless GL before mujoco)
from reboot_lerobot.data import schemas as S  # noqa: E402
from reboot_lerobot.data.prior import PriorSource, PriorSpec, load_prior  # noqa: E402
from reboot_lerobot.data.reader import load_frames  # noqa: E402
from reboot_lerobot.data.writer import EpisodeWriter, ReplayWriter  # noqa: E402
from reboot_lerobot.hand.features import ACTION_KEYS, CAMERAS, state_vector  # noqa: E402

SIZE = 128
EP_LEN = 50


def render_frames(n: int) -> list[dict]:
    from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig
    from reboot_lerobot.sim.reboot_hand_sim import RebootHandSim

    robot = RebootHandSim(RebootHandSimConfig(object="three_prong", image_size=SIZE, seed=0))
    robot.connect()
    rng = np.random.default_rng(0)
    frames = []
    obs = robot.get_observation()
    for _ in range(n):
        q = state_vector(obs).astype(np.float64)
        q[:16] += rng.uniform(-0.15, 0.15, 16)
        robot.send_action(dict(zip(ACTION_KEYS, map(float, q))))
        obs = robot.get_observation()
        frames.append({S.STATE: state_vector(obs), **{S.image_key(c): obs[c].copy() for c in CAMERAS}})
    robot.disconnect()
    return frames


def write(root: Path, frames: list[dict], n: int, storage: str) -> tuple[float, float, float]:
    """Frames/s to disk (first add_frame to the last episode flushed) and caller-side add_frame cost (ms)."""
    w = EpisodeWriter(root, "local/bench", S.replay_features(SIZE, storage=storage), card=False,
                      reboot_meta={"kind": "replay"})
    rw = ReplayWriter(w, "three_prong_pose_a")
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    written = 0
    while written < n:
        for t in range(EP_LEN):
            rw.add_step(frames[(written + t) % len(frames)], rng.uniform(-1, 1, 16), 0.0)
        rw.end_episode(frames[(written + EP_LEN) % len(frames)], terminated=False, truncated=True)
        written += EP_LEN + 1
    w.flush()
    dt = time.perf_counter() - t0
    w.close()
    put = np.array(w.put_seconds) * 1e3
    return written / dt, float(put.mean()), float(np.percentile(put, 99))


def dir_bytes(root: Path) -> int:
    return sum(p.stat().st_size for sub in ("data", "videos") for p in (root / sub).rglob("*") if p.is_file())


def read_fps(root: Path, storage: str) -> float:
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset("local/bench", root=root, video_backend="pyav")
    idx = np.random.default_rng(0).permutation(len(ds))
    t0 = time.perf_counter()
    for i in idx:
        ds[int(i)]
    return len(idx) / (time.perf_counter() - t0)


def stock_replay_buffer_fps(root: Path, n: int) -> float:
    """LeRobot's own path: ReplayBuffer.from_lerobot_dataset over the first n frames."""
    from lerobot.datasets import LeRobotDataset
    from lerobot.rl.buffer import ReplayBuffer

    ds = LeRobotDataset(
        "local/bench", root=root, video_backend="pyav", episodes=list(range(n // (EP_LEN + 1)))
    )
    keys = [S.STATE] + [S.image_key(c) for c in CAMERAS]
    t0 = time.perf_counter()
    ReplayBuffer.from_lerobot_dataset(
        ds, device="cpu", state_keys=keys, capacity=len(ds), optimize_memory=True
    )
    return len(ds) / (time.perf_counter() - t0)


def replicate(src: Path, dst: Path, rows: int) -> None:
    """A `rows`-row dataset from copies of src's data files (fresh index / episode_index, same PNG bytes)."""
    shutil.copytree(src / "meta", dst / "meta")
    base = pa.concat_tables([pq.read_table(f) for f in sorted((src / "data").glob("*/*.parquet"))])
    n_ep = int(pc_max(base.column("episode_index"))) + 1
    done, copy = 0, 0
    while done < rows:
        t = base.slice(0, min(len(base), rows - done))
        t = t.set_column(t.column_names.index("index"), "index", pa.array(np.arange(done, done + len(t))))
        ep = t.column("episode_index").to_numpy() + copy * n_ep
        t = t.set_column(t.column_names.index("episode_index"), "episode_index", pa.array(ep))
        path = dst / "data" / f"chunk-{copy // 1000:03d}" / f"file-{copy % 1000:03d}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(t, path)
        done += len(t)
        copy += 1
    info = json.loads((dst / "meta" / "info.json").read_text())
    info.update(total_frames=done, total_episodes=copy * n_ep, splits={"train": f"0:{copy * n_ep}"})
    (dst / "meta" / "info.json").write_text(json.dumps(info, indent=4))


def pc_max(col) -> int:
    import pyarrow.compute as pc

    return pc.max(col).as_py()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=408, help="frames written per storage mode")
    ap.add_argument("--prior", type=int, default=60_000, help="transitions loaded into the prior format")
    ap.add_argument("--workers", type=int, default=2, help="PNG decoding threads")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="bench-data-"))
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    print("load:", os.getloadavg(), "cpus:", os.cpu_count(), flush=True)

    frames = render_frames(100)
    res: dict[str, float] = {}
    for storage in ("image", "video"):
        fps, put_ms, put_p99 = write(out / storage, frames, args.frames, storage)
        nbytes = dir_bytes(out / storage)
        total = json.loads((out / storage / "meta" / "info.json").read_text())["total_frames"]
        print(f"{storage}: write {fps:.0f} frames/s, add_frame {put_ms:.3f} ms mean / {put_p99:.3f} ms p99, "
              f"{nbytes / total:.0f} B/frame", flush=True)
        res[f"write_fps_{storage}"] = fps
        res[f"add_frame_ms_{storage}"] = put_ms
        res[f"bytes_per_transition_{storage}"] = nbytes / total
        res[f"read_fps_{storage}"] = read_fps(out / storage, storage)
        print(
            f"{storage}: stock LeRobotDataset random read {res[f'read_fps_{storage}']:.0f} frames/s",
            flush=True,
        )
        t0 = time.perf_counter()
        bulk = load_frames(root=out / storage, workers=args.workers)
        res[f"bulk_read_fps_{storage}"] = len(bulk[S.STATE]) / (time.perf_counter() - t0)
        print(f"{storage}: load_frames bulk read {res[f'bulk_read_fps_{storage}']:.0f} frames/s", flush=True)

    res["stock_replay_buffer_fps"] = stock_replay_buffer_fps(out / "image", min(204, args.frames))
    print(
        f"stock ReplayBuffer.from_lerobot_dataset: {res['stock_replay_buffer_fps']:.0f} frames/s", flush=True
    )

    big = out / "prior"
    replicate(out / "image", big, int(args.prior * 1.03) + 1)
    spec = PriorSpec(image_size=SIZE)
    t0 = time.perf_counter()
    data = load_prior([PriorSource(root=str(big))], spec, num_transitions=args.prior, rng=0,
                      num_workers=args.workers)
    dt = time.perf_counter() - t0
    res["prior_load_s"] = dt
    print(
        f"load_prior: {len(data)} transitions ({data.num_frames} frames, 2 cameras {SIZE}px) in {dt:.1f} s = "
        f"{len(data) / dt:.0f} transitions/s; stock would take "
        f"{len(data) / res['stock_replay_buffer_fps']:.0f} s",
        flush=True,
    )
    print("load:", os.getloadavg(), flush=True)
    print(
        json.dumps(
            {
                "write_fps": round(res["write_fps_image"], 1),
                "read_fps": round(res["read_fps_image"], 1),
                "prior_load_60k_s": round(dt * 60_000 / max(1, len(data)), 2),
                "bytes_per_transition_image": round(res["bytes_per_transition_image"]),
                "bytes_per_transition_video": round(res["bytes_per_transition_video"]),
                "write_fps_video": round(res["write_fps_video"], 1),
                "read_fps_video": round(res["read_fps_video"], 1),
                "bulk_read_fps_image": round(res["bulk_read_fps_image"], 1),
                "bulk_read_fps_video": round(res["bulk_read_fps_video"], 1),
                "add_frame_ms": round(res["add_frame_ms_image"], 3),
                "stock_replay_buffer_fps": round(res["stock_replay_buffer_fps"], 1),
                "prior_transitions": len(data),
            }
        )
    )


if __name__ == "__main__":
    main()
