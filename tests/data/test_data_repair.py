"""Repair never destroys recorded data: only the open episode may go, the rest is quarantined on request."""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import signal
from pathlib import Path

import numpy as np
import pytest

from reboot_lerobot.data import checksums
from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.quarantine import quarantine_root
from reboot_lerobot.data.repair import DamagedDatasetError, repair_dataset
from reboot_lerobot.data.writer import EpisodeWriter, ReplayWriter
from reboot_lerobot.failpoints import run_with_kill_point

META = {"kind": "replay", "task": "t_pipe", "object": "t_pipe", "reward_type": "vice"}


def _obs(v: float, size: int = 16) -> dict:
    return {"observation.state": np.full(19, v, np.float32),
            "observation.images.overhead": np.full((size, size, 3), int(v), np.uint8),
            "observation.images.palm": np.full((size, size, 3), int(v), np.uint8)}


def _record(root: Path, n: int, steps: int = 3, start: int = 0, storage: str = "image") -> None:
    size = 32 if storage == "video" else 16  # SVT-AV1 needs more than 16 px
    with EpisodeWriter(root, "local/r", S.replay_features(image_size=size, storage=storage), background=False,
                       card=False, reboot_meta=META) as w:
        rw = ReplayWriter(w, "t_pipe")
        for ep in range(start, start + n):
            for t in range(steps):
                rw.add_step(_obs(10 * ep + t, size), np.full(16, ep), float(ep))
            rw.end_episode(_obs(10 * ep + steps, size), terminated=False, truncated=True)


def _data_file(root: Path, ep: int) -> Path:
    import pyarrow.parquet as pq

    meta = pq.read_table(sorted((root / "meta" / "episodes").rglob("*.parquet"))).to_pylist()
    row = next(r for r in meta if r["episode_index"] == ep)
    return root / f"data/chunk-{row['data/chunk_index']:03d}/file-{row['data/file_index']:03d}.parquet"


def _tree(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _states(root: Path) -> list[float]:
    """First state value of each episode, through LeRobot's own reader."""
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset("local/r", root=root, video_backend="pyav")
    eps = ds.meta.episodes
    return [float(ds[int(eps[i]["dataset_from_index"])]["observation.state"][0]) for i in range(len(eps))]


@pytest.mark.parametrize("damaged", [0, 1])
def test_damaged_episode_is_quarantined_and_later_ones_kept(tmp_path: Path, damaged: int) -> None:
    root = tmp_path / "ds"
    _record(root, 4)
    bad = _data_file(root, damaged)
    bad.write_bytes(bad.read_bytes()[:-40])  # a footer cut short: not the episode a kill left open
    bad_bytes, before = bad.read_bytes(), _tree(root)

    with pytest.raises(DamagedDatasetError, match=rf"(?s)episodes \[{damaged}\].*quarantine_damaged=True"):
        repair_dataset(root)
    assert _tree(root) == before  # refused: nothing changed
    with pytest.raises(DamagedDatasetError):  # reopening for writing refuses too, and deletes nothing
        EpisodeWriter(root, "local/r", S.replay_features(image_size=16), reboot_meta=META)
    assert _tree(root) == before

    report = repair_dataset(root, quarantine_damaged=True)
    assert (
        report.kept_episodes == 3 and report.quarantined_episodes == [damaged] and not report.dropped_episodes
    )
    rel = str(bad.relative_to(root))
    assert rel in report.quarantined_paths
    qdir = Path(report.quarantine_dir)
    assert qdir.parent == quarantine_root(root) and (qdir / rel).read_bytes() == bad_bytes  # byte for byte
    manifest = json.loads((qdir / "manifest.json").read_text())
    assert any(e["path"] == rel and e["episodes"] == [damaged] for e in manifest["entries"])
    expected = [10.0 * ep for ep in range(4) if ep != damaged]
    assert _states(root) == expected  # intact later episodes kept, renumbered 0..2
    assert not repair_dataset(root).changed  # idempotent
    _record(root, 1, start=9)  # and the dataset can be appended to again
    assert _states(root) == expected + [90.0]


def test_reopen_after_kill_in_first_episode_never_deletes_the_root(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    _record(root, 2)
    first = _data_file(root, 0)
    first.write_bytes(first.read_bytes()[:-40])
    with pytest.raises(DamagedDatasetError):
        EpisodeWriter(root, "local/r", S.replay_features(image_size=16), reboot_meta=META)
    assert root.exists() and first.exists()  # the old code deleted the whole root here


def _unseal(root: Path, episode: int) -> None:
    """What a kill before the episode's seal leaves: its files are not in the checksum manifest yet."""
    checksums.forget(root, [r for r in checksums.read_manifest(root)
                            if r.endswith((f"file-{episode:03d}.parquet", f"file-{episode:03d}.mp4"))])


def test_only_the_open_episode_is_dropped_without_a_flag(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    _record(root, 3)
    last = _data_file(root, 2)
    _unseal(root, 2)
    last.write_bytes(last.read_bytes()[:-40])  # the newest episode, not sealed yet: the one a kill interrupts
    report = repair_dataset(root)
    assert report.kept_episodes == 2 and report.dropped_episodes == [2] and not report.quarantined_paths
    assert _states(root) == [0.0, 10.0]


def test_the_newest_sealed_episode_cut_short_is_damage_not_the_open_episode(tmp_path: Path) -> None:
    """A kill cannot shorten a sealed file: the newest complete episode's data cut short is refused, and set
    aside (never deleted) with the flag."""
    root = tmp_path / "ds"
    _record(root, 3)
    last = _data_file(root, 2)
    last.write_bytes(last.read_bytes()[:-40])
    with pytest.raises(DamagedDatasetError, match="sha256 recorded when it was sealed"):
        repair_dataset(root)
    assert last.exists()
    report = repair_dataset(root, quarantine_damaged=True)
    assert report.kept_episodes == 2 and not report.dropped_episodes and report.quarantined_episodes == [2]
    assert any(p.startswith("data/") for p in report.quarantined_paths)
    assert not checksums.mismatched(root)


@pytest.mark.parametrize("episode", [0, 1])
def test_flipped_bytes_in_a_sealed_data_file_are_refused_then_set_aside(tmp_path: Path, episode: int) -> None:
    root = tmp_path / "ds"
    _record(root, 3)
    path = _data_file(root, episode)
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 3] ^= 0x5A  # inside the column data: the file still opens, a value changed
    path.write_bytes(bytes(raw))
    with pytest.raises(DamagedDatasetError, match=f"{path.name}: its bytes differ"):
        EpisodeWriter(root, "local/r", S.replay_features(image_size=16), reboot_meta=META)
    report = repair_dataset(root, quarantine_damaged=True)
    assert report.quarantined_episodes == [episode] and report.kept_episodes == 2
    assert quarantine_root(root).exists()


def test_missing_video_of_a_middle_episode_is_quarantined(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    _record(root, 3, storage="video")
    vids = sorted((root / "videos" / "observation.images.palm").rglob("*.mp4"))
    assert len(vids) == 3
    vids[1].unlink()  # someone deleted it by hand
    with pytest.raises(DamagedDatasetError, match="episode 1"):
        repair_dataset(root)
    report = repair_dataset(root, quarantine_damaged=True)
    assert report.kept_episodes == 2 and report.quarantined_episodes == [1]
    assert str(_data_file_rel(report)) in report.quarantined_paths
    assert _states(root) == [0.0, 20.0]


def _data_file_rel(report) -> str:
    return next(p for p in report.quarantined_paths if p.startswith("data/"))


def test_resume_with_another_task_is_refused(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    _record(root, 1)
    with pytest.raises(ValueError, match="task: recorded 't_pipe', requested 'football'"):
        EpisodeWriter(
            root, "local/r", S.replay_features(image_size=16), reboot_meta={**META, "task": "football"}
        )
    assert json.loads((root / "meta" / "reboot.json").read_text())["task"] == "t_pipe"  # not rewritten


def test_a_repair_killed_half_way_is_finished_by_the_next_one(tmp_path: Path) -> None:
    from reboot_lerobot.data.repair import repair_dataset

    root = tmp_path / "ds"
    _record(root, 4)
    bad = _data_file(root, 1)
    bad.write_bytes(bad.read_bytes()[:-40])
    proc = multiprocessing.get_context("forkserver").Process(
        target=run_with_kill_point, args=("repair.data_rewritten", repair_dataset, root, True))
    proc.start()
    proc.join(120)
    assert proc.exitcode == -signal.SIGKILL
    report = repair_dataset(root)  # the damaged file is already set aside: no flag needed to finish
    assert report.kept_episodes == 3 and not report.quarantined_paths
    assert _states(root) == [0.0, 20.0, 30.0]


def _flip_middle(path: Path) -> None:
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 3] ^= 0x5A
    path.write_bytes(bytes(raw))


def test_damage_is_refused_by_the_freeze_and_the_push_and_nothing_changes(tmp_path: Path) -> None:
    """Freezing rewards would record a damaged file's bytes as its good checksum, and a push would upload it:
    both refuse, naming the file, and leave the folder as it was."""
    from reboot_lerobot.data.freeze import freeze_rewards
    from reboot_lerobot.data.hub import push_dataset

    root = tmp_path / "ds"
    _record(root, 3)
    _flip_middle(_data_file(root, 1))
    before = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    with pytest.raises(
        DamagedDatasetError, match="no reward was frozen: data/chunk-000/file-001.parquet: its bytes"
    ):
        freeze_rewards(
            root, lambda obs: np.zeros(len(next(iter(obs.values()))), np.float32), checkpoint_id="x"
        )
    with pytest.raises(DamagedDatasetError, match="nothing was pushed"):
        push_dataset(root, "alice/damaged")
    assert {p: p.read_bytes() for p in root.rglob("*") if p.is_file()} == before


def test_a_push_refuses_the_unfinished_episode_of_a_killed_writer(tmp_path: Path) -> None:
    from reboot_lerobot.data.hub import push_dataset

    root = tmp_path / "ds"
    _record(root, 2)
    _unseal(root, 1)
    last = _data_file(root, 1)
    last.write_bytes(last.read_bytes()[:-40])
    with pytest.raises(
        DamagedDatasetError, match="unfinished episode of a killed writer; nothing was pushed"
    ):
        push_dataset(root, "alice/unfinished")


def test_a_dataset_whose_every_episode_was_set_aside_reopens(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    _record(root, 1)
    _flip_middle(_data_file(root, 0))
    assert repair_dataset(root, quarantine_damaged=True).kept_episodes == 0
    _record(root, 1)  # the writer reopens the now empty root and records into it
    assert checksums.read_manifest(root) and not checksums.mismatched(root)
