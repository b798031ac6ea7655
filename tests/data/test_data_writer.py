"""Writer: crash safety under SIGKILL, the non-blocking control-loop path, and the replay row layout."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from reboot_lerobot.data import checksums
from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.repair import repair_dataset
from reboot_lerobot.data.writer import EpisodeWriter, ReplayWriter

CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    import reboot_lerobot
    from reboot_lerobot.data import schemas as S
    from reboot_lerobot.data.writer import EpisodeWriter
    root, storage, mode = sys.argv[1], sys.argv[2], sys.argv[3]
    w = EpisodeWriter(root, "local/crash", S.replay_features(image_size=32, storage=storage),
                      reboot_meta={"kind": "replay", "task": "t_pipe"},
                      on_episode_saved=lambda i: print("SAVED", i, flush=True))
    rng = np.random.default_rng(0)
    def frame(ep, t):
        return {"observation.state": np.full(19, ep, np.float32),
                "observation.images.overhead": rng.integers(0, 255, (32, 32, 3), dtype=np.uint8),
                "observation.images.palm": rng.integers(0, 255, (32, 32, 3), dtype=np.uint8),
                "action": np.full(16, t, np.float32), "next.reward": np.array([t], np.float32),
                "next.done": np.array([False]), "next.truncated": np.array([False]),
                "next.success": np.array([False]), "complementary_info.reward_source": np.array([1]),
                "complementary_info.is_final_obs": np.array([False]), "task": "t_pipe"}
    ep = w.num_episodes
    while True:
        for t in range(12):
            w.add_frame(frame(ep, t))
            if mode == "free":
                time.sleep(0.002)
            if mode == "mid" and t == 6 and ep >= 2:
                w.flush()
                print("MID", ep, flush=True)
                time.sleep(60)
        w.save_episode()
        if mode == "mid":
            w.flush()
        ep += 1
""")


def _spawn(root: Path, storage: str, mode: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", CHILD, str(root), storage, mode], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, env={**os.environ})


def _check_loads(root: Path, n_eps: int) -> None:
    from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata("local/crash", root=root)
    assert meta.total_episodes == n_eps and meta.total_frames == 12 * n_eps
    ds = LeRobotDataset("local/crash", root=root, video_backend="pyav")
    assert len(ds) == 12 * n_eps
    for ep in range(n_eps):
        item = ds[12 * ep + 11]
        assert int(item["episode_index"]) == ep and float(item["observation.state"][0]) == ep
        assert item["observation.images.palm"].shape == (3, 32, 32)


@pytest.mark.parametrize("storage", ["image", "video"])
def test_sigkill_mid_episode_keeps_every_earlier_episode(tmp_path, storage):
    root = tmp_path / "ds"
    proc = _spawn(root, storage, "mid")
    for line in proc.stdout:
        if line.startswith("MID"):
            break
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert (root / "images").exists()  # the episode in progress left its staged frames behind
    report = repair_dataset(root)
    assert report.kept_episodes == 2 and "images" in report.removed_paths
    _check_loads(root, 2)
    # Reopening appends after the surviving episodes.
    w = EpisodeWriter(root, "local/crash", S.replay_features(image_size=32, storage=storage))
    assert w.num_episodes == 2
    w.close()


def test_sigkill_at_random_times_loses_at_most_the_episode_in_progress(tmp_path):
    """Kills land anywhere: inside add_frame, save_episode, finalize or resume of the background thread."""
    root = tmp_path / "ds"
    rng = np.random.default_rng(1)
    for _ in range(2):
        proc = _spawn(root, "image", "free")
        saved = -1
        t_end = None
        for line in proc.stdout:
            if line.startswith("SAVED"):
                saved = int(line.split()[1])
                t_end = t_end or time.time() + rng.uniform(0.05, 0.8)
            if t_end and time.time() >= t_end:
                break
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        w = EpisodeWriter(root, "local/crash", S.replay_features(image_size=32))
        n = w.num_episodes
        w.close()
        assert n >= saved + 1 >= 1  # every episode reported durable before the kill is there
        _check_loads(root, n)


def test_repair_truncated_metadata_file(tmp_path):
    root = tmp_path / "ds"
    with EpisodeWriter(root, "local/crash", S.replay_features(image_size=32), background=False,
                       reboot_meta={"kind": "replay"}) as w:
        rw = ReplayWriter(w, "t_pipe")
        for _ in range(3):
            for t in range(5):
                rw.add_step(_obs(32, t), np.zeros(16), 0.0)
            rw.end_episode(_obs(32, 9), terminated=False, truncated=True)
    last = sorted((root / "meta" / "episodes").glob("*/*.parquet"))[-1]
    # a footer cut short, as a kill inside close() leaves it: before the seal, so before its checksum is
    # recorded
    checksums.forget(root, [r for r in checksums.read_manifest(root) if r.endswith(last.name)])
    last.write_bytes(last.read_bytes()[:-20])
    report = repair_dataset(root)
    assert report.kept_episodes == 2 and report.dropped_episodes == [2]
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 2 and info["total_frames"] == 12
    stats = json.loads((root / "meta" / "stats.json").read_text())
    assert stats["next.reward"]["count"] == [12]
    assert not repair_dataset(root).changed  # idempotent


def _obs(size: int, v: float) -> dict:
    return {"observation.state": np.full(19, v, np.float32),
            "observation.images.overhead": np.full((3, size, size), int(v), np.uint8),  # CHW batch convention
            "observation.images.palm": np.full((size, size, 3), int(v), np.uint8)}


def test_replay_rows_and_final_observation(tmp_path):
    from lerobot.datasets import LeRobotDataset

    root = tmp_path / "replay"
    w = EpisodeWriter(root, "local/replay", S.replay_features(image_size=16), reboot_meta={"kind": "replay"})
    rw = ReplayWriter(w, "football")
    for t in range(4):
        rw.add_step(_obs(16, t), np.full(16, t), reward=float(t), success=t == 3,
                    reward_source=S.RewardSource.VICE_LIVE)
    rw.end_episode(_obs(16, 4), terminated=True, truncated=False)
    w.close()
    per_frame_ms = 1e3 * np.mean(w.put_seconds)
    assert per_frame_ms < 20, f"add_frame blocks the control loop for {per_frame_ms:.1f} ms"
    ds = LeRobotDataset("local/replay", root=root, video_backend="pyav")
    assert len(ds) == 5
    final = ds[4]
    assert bool(final["complementary_info.is_final_obs"]) and float(final["next.reward"]) == 0.0
    assert float(final["observation.state"][0]) == 4.0  # o_T is stored once, as its own row
    assert bool(ds[3]["next.done"]) and not bool(ds[3]["next.truncated"]) and bool(ds[3]["next.success"])
    assert int(ds[2]["complementary_info.reward_source"]) == int(S.RewardSource.VICE_LIVE)
    assert np.allclose(ds[4]["action"].numpy(), 3.0)  # action repeated on the final row
    assert (root / "README.md").exists()


def test_schema_mismatch_on_reopen_names_the_field(tmp_path):
    root = tmp_path / "ds"
    with EpisodeWriter(root, "local/x", S.replay_features(image_size=16), background=False) as w:
        rw = ReplayWriter(w, "t_pipe")
        rw.add_step(_obs(16, 0), np.zeros(16), 0.0)
        rw.end_episode(_obs(16, 1), False, True)
    with pytest.raises(ValueError, match=r"observation.images.overhead.shape"):
        EpisodeWriter(root, "local/x", S.replay_features(image_size=32))


def test_bad_storage_is_named():
    with pytest.raises(ValueError, match="storage='image'"):
        S.replay_features(storage="mp4")
