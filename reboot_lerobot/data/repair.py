"""Bring a LeRobot v3.0 dataset whose writer was killed back to its last complete episode.

What a SIGKILL leaves behind (LeRobot 0.6.1, measured by ``tests/test_data_writer.py``): the data and
``meta/episodes`` parquet files still open in a ``ParquetWriter`` have no footer and cannot be read at all;
``info.json`` / ``stats.json`` may already count an episode whose metadata never reached disk; temporary PNG
frames (``images/``) and temporary mp4 directories (``tmp*``) of the episode in progress are left over; and
``info.json``, ``stats.json`` or ``tasks.parquet`` can be cut short if the kill lands inside their (non-atomic)
rewrite. ``EpisodeWriter`` closes every parquet file at the end of each episode, so at most the episode in
progress is affected; this module removes it and makes the metadata agree with what is left.
"""

from __future__ import annotations

import json
import logging
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from reboot_lerobot.data.meta import read_reboot_meta

log = logging.getLogger(__name__)

INFO = "meta/info.json"
STATS = "meta/stats.json"
TASKS = "meta/tasks.parquet"


@dataclass
class RepairReport:
    kept_episodes: int = 0
    kept_frames: int = 0
    dropped_episodes: list[int] = field(default_factory=list)
    removed_paths: list[str] = field(default_factory=list)
    rewritten: list[str] = field(default_factory=list)

    @property
    def changed(self) -> bool:
        return bool(self.dropped_episodes or self.removed_paths or self.rewritten)


def _read_table(path: Path) -> pa.Table | None:
    try:
        return pq.read_table(path)
    except (pa.ArrowInvalid, OSError):
        return None


def _load_json(path: Path) -> dict | None:
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError):
        return None


def _rel(root: Path, p: Path) -> str:
    return str(p.relative_to(root))


def _remove(root: Path, p: Path, report: RepairReport) -> None:
    if p.is_dir():
        shutil.rmtree(p)
    elif p.exists():
        p.unlink()
    report.removed_paths.append(_rel(root, p))


def _rebuild_info(root: Path) -> dict:
    """info.json from the schema our writer saved in meta/reboot.json (only when info.json was cut short)."""
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION
    from lerobot.datasets.feature_utils import create_empty_dataset_info
    from lerobot.utils.constants import DEFAULT_FEATURES

    saved = read_reboot_meta(root).get("schema")
    if not saved:
        raise RuntimeError(f"{root / INFO} is unreadable and {root}/meta/reboot.json holds no schema to rebuild "
                           "it from; restore meta/info.json from a backup or the Hub copy")
    features = {**saved["features"], **DEFAULT_FEATURES}
    for ft in features.values():
        ft["shape"] = tuple(ft["shape"])
    info = create_empty_dataset_info(CODEBASE_VERSION, saved["fps"], features, saved["use_videos"],
                                     saved.get("robot_type"))
    return info.to_dict()


def _episode_stats(row: dict) -> dict[str, dict[str, np.ndarray]]:
    stats: dict[str, dict[str, np.ndarray]] = {}
    for key, value in row.items():
        if not key.startswith("stats/") or value is None:
            continue
        _, rest = key.split("/", 1)
        feat, stat = rest.rsplit("/", 1)
        stats.setdefault(feat, {})[stat] = np.asarray(value if stat != "count" else np.atleast_1d(value))
    return stats


def _frames_per_episode(table: pa.Table) -> dict[int, int]:
    eps, counts = np.unique(table.column("episode_index").to_numpy(), return_counts=True)
    return {int(e): int(c) for e, c in zip(eps, counts)}


def repair_dataset(root: str | Path) -> RepairReport:
    """Truncate the dataset at ``root`` to its longest prefix of complete, readable episodes.

    Idempotent and cheap on a healthy dataset (it reads parquet footers and one column per data file).
    """
    root = Path(root)
    report = RepairReport()
    if not (root / "meta").is_dir():
        raise FileNotFoundError(f"{root} is not a LeRobot dataset (no meta/ folder); pass the dataset's root")

    # Leftovers of the episode in progress: staged PNG frames and temporary mp4 folders.
    for p in [root / "images", *root.glob("tmp*")]:
        if p.exists():
            _remove(root, p, report)

    info = _load_json(root / INFO)
    if info is None:
        info = _rebuild_info(root)
        report.rewritten.append(INFO)
    video_keys = [k for k, ft in info["features"].items() if ft["dtype"] == "video"]

    # Episode metadata: drop files without a footer.
    ep_tables: dict[Path, pa.Table] = {}
    for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        table = _read_table(path)
        if table is None:
            _remove(root, path, report)
        else:
            ep_tables[path] = table
    rows: list[dict] = []
    for path, table in ep_tables.items():
        for row in table.to_pylist():
            row["_meta_file"] = path
            rows.append(row)
    rows.sort(key=lambda r: r["episode_index"])

    # Data files: readable ones and how many frames of each episode they hold.
    data_frames: dict[Path, dict[int, int]] = {}
    for path in sorted((root / "data").glob("*/*.parquet")):
        table = _read_table(path)
        if table is None:
            _remove(root, path, report)
        else:
            data_frames[path] = _frames_per_episode(table.select(["episode_index"]))

    kept: list[dict] = []
    for expected, row in enumerate(rows):
        data_path = root / info["data_path"].format(chunk_index=row["data/chunk_index"],
                                                    file_index=row["data/file_index"])
        ok = row["episode_index"] == expected and data_frames.get(data_path, {}).get(expected) == row["length"]
        for vk in video_keys if ok else []:
            vpath = root / info["video_path"].format(video_key=vk, chunk_index=row[f"videos/{vk}/chunk_index"],
                                                     file_index=row[f"videos/{vk}/file_index"])
            ok = ok and vpath.exists() and vpath.stat().st_size > 0
        if not ok:
            break
        row["_data_file"] = data_path
        kept.append(row)
    kept_ids = {r["episode_index"] for r in kept}
    report.dropped_episodes = sorted({r["episode_index"] for r in rows} - kept_ids)
    stale_count = info.get("total_episodes", 0) != len(kept)
    if stale_count and not report.dropped_episodes:
        report.dropped_episodes = list(range(len(kept), int(info.get("total_episodes", 0))))

    # Episode metadata files holding dropped episodes: rewrite with the kept rows only (or remove).
    for path, table in ep_tables.items():
        ids = table.column("episode_index").to_numpy()
        keep = np.isin(ids, list(kept_ids))
        if keep.all():
            continue
        if not keep.any():
            _remove(root, path, report)
        else:
            pq.write_table(table.filter(pa.array(keep)), path)
            report.rewritten.append(_rel(root, path))

    # Data files: remove orphans, filter mixed ones.
    referenced = {r["_data_file"] for r in kept}
    for path, per_ep in data_frames.items():
        if path not in referenced:
            _remove(root, path, report)
        elif set(per_ep) - kept_ids:
            table = pq.read_table(path)
            pq.write_table(table.filter(pc.is_in(table.column("episode_index"),
                                                         value_set=pa.array(sorted(kept_ids)))), path)
            report.rewritten.append(_rel(root, path))

    # Video files no kept episode points at (an mp4 moved in place before its metadata was written).
    for vk in video_keys:
        used = {root / info["video_path"].format(video_key=vk, chunk_index=r[f"videos/{vk}/chunk_index"],
                                                 file_index=r[f"videos/{vk}/file_index"]) for r in kept}
        for path in sorted((root / "videos" / vk).glob("*/*.mp4")):
            if path not in used:
                _remove(root, path, report)

    # Tasks: rebuild from the episodes if the file was cut short.
    if (root / TASKS).exists() and _read_table(root / TASKS) is None:
        _remove(root, root / TASKS, report)
    if not (root / TASKS).exists() and kept:
        names: list[str] = []
        for r in kept:
            names += [t for t in r["tasks"] if t not in names]
        pd.DataFrame({"task_index": range(len(names))}, index=pd.Index(names, name="task")).to_parquet(root / TASKS)
        report.rewritten.append(TASKS)
    num_tasks = len(pd.read_parquet(root / TASKS)) if (root / TASKS).exists() else 0

    report.kept_episodes = len(kept)
    report.kept_frames = int(sum(r["length"] for r in kept))
    stats_ok = _load_json(root / STATS) is not None or not kept
    if report.changed or not stats_ok:
        from lerobot.datasets.compute_stats import aggregate_stats
        from lerobot.datasets.io_utils import write_stats

        info.update(total_episodes=report.kept_episodes, total_frames=report.kept_frames, total_tasks=num_tasks,
                    splits={"train": f"0:{report.kept_episodes}"})
        _write_json(root / INFO, info)
        if kept:
            write_stats(aggregate_stats([_episode_stats(r) for r in kept]), root)
        elif (root / STATS).exists():
            (root / STATS).unlink()
        report.rewritten += [INFO, STATS]
    if report.changed:
        log.warning("repaired %s: kept %d episodes (%d frames), dropped %s, removed %s", root,
                    report.kept_episodes, report.kept_frames, report.dropped_episodes, report.removed_paths)
    return report


def _write_json(path: Path, payload: dict) -> None:
    tmp = path.with_suffix(".json.tmp")
    with open(tmp, "w") as f:
        json.dump(payload, f, indent=4, ensure_ascii=False)
    tmp.replace(path)
