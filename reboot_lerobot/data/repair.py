"""Bring a LeRobot v3.0 dataset whose writer was killed back to a consistent state, without losing recorded data.

What a SIGKILL leaves behind (LeRobot 0.6.1, measured by ``tests/test_data_writer.py``): the data and
``meta/episodes`` parquet files still open in a ``ParquetWriter`` have no footer and cannot be read at all;
``info.json`` / ``stats.json`` may already count an episode whose metadata never reached disk; temporary PNG
frames (``images/``) and temporary mp4 directories (``tmp*``) of the episode in progress are left over.
``EpisodeWriter`` closes every parquet file at the end of each episode, so a kill can only hit the *open*
episode: the one after the last complete episode, whose files are the newest. Repair removes that one alone.

Anything else that is unreadable or inconsistent (a damaged file in the middle, a missing video) is not the
trace of a kill, and repair never deletes it: it refuses (``DamagedDatasetError``, naming every file and
episode) unless called with ``quarantine_damaged=True``, which moves those files byte for byte to
``<root>.quarantine/<time>/`` (``reboot_lerobot.data.quarantine``), keeps every intact later episode and
renumbers the kept episodes so that the v3.0 indices stay contiguous. Every rewritten file goes through a
temporary file, fsync and rename (``reboot_lerobot.data.atomic``).
"""  # noqa: E501

from __future__ import annotations

import argparse
import json
import logging
import re
import shutil
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from reboot_lerobot.data import checksums
from reboot_lerobot.data.atomic import TMP_PREFIX, atomic_write, atomic_write_json, atomic_write_parquet
from reboot_lerobot.data.meta import read_reboot_meta
from reboot_lerobot.data.quarantine import Quarantine, quarantine_root
from reboot_lerobot.errors import UserError
from reboot_lerobot.failpoints import kill_point

log = logging.getLogger(__name__)

INFO = "meta/info.json"
STATS = "meta/stats.json"
TASKS = "meta/tasks.parquet"
FLAG = (
    "quarantine_damaged=True (reboot-train --quarantine_damaged=true, or python -m "
    "reboot_lerobot.data.repair "
    "<root> --quarantine-damaged)"
)


class DamagedDatasetError(UserError, RuntimeError):
    """The dataset holds damage a kill cannot explain; nothing was changed on disk."""


@dataclass
class RepairReport:
    kept_episodes: int = 0
    kept_frames: int = 0
    dropped_episodes: list[int] = field(default_factory=list)  # the open episode (at most one), removed
    removed_paths: list[str] = field(default_factory=list)  # leftovers of the open episode, deleted
    quarantined_episodes: list[int] = field(default_factory=list)  # original indices, set aside
    quarantined_paths: list[str] = field(default_factory=list)
    quarantine_dir: str | None = None
    renumbered: dict[int, int] = field(default_factory=dict)  # old episode index -> new
    rewritten: list[str] = field(default_factory=list)

    @property
    def changed(self) -> bool:
        return bool(self.dropped_episodes or self.removed_paths or self.rewritten or self.quarantined_paths)

    def summary(self) -> str:
        parts = [f"kept {self.kept_episodes} episodes ({self.kept_frames} frames)"]
        if self.dropped_episodes:
            parts.append(f"dropped the episode in progress {self.dropped_episodes}")
        if self.quarantined_paths:
            parts.append(
                f"set aside episodes {self.quarantined_episodes} and files {self.quarantined_paths} in "
                f"{self.quarantine_dir}"
            )
        if self.renumbered:
            parts.append(f"renumbered episodes {self.renumbered}")
        return "; ".join(parts)


def _read_table(path: Path) -> pa.Table | None:
    try:
        return pq.read_table(path)
    except (pa.ArrowInvalid, OSError):
        return None


def _load_json(path: Path) -> dict | None:
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return None


def _rel(root: Path, p: Path) -> str:
    return str(p.relative_to(root))


def _file_key(path: Path) -> tuple[int, int]:
    """(chunk, file) numbers of a LeRobot `.../chunk-000/file-001.parquet` path (-1 where absent); files of
    later episodes sort later."""
    chunk = re.search(r"chunk-(\d+)", path.parent.name)
    file = re.search(r"file-(\d+)", path.name)
    return (int(chunk.group(1)) if chunk else -1, int(file.group(1)) if file else -1)


def _rebuild_info(root: Path) -> dict:
    """info.json from the schema our writer saved in meta/reboot.json (only when info.json was cut short)."""
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION
    from lerobot.datasets.feature_utils import create_empty_dataset_info
    from lerobot.utils.constants import DEFAULT_FEATURES

    saved = read_reboot_meta(root).get("schema")
    if not saved:
        raise RuntimeError(
            f"{root / INFO} is unreadable and {root}/meta/reboot.json holds no schema to rebuild "
            "it from; restore meta/info.json from a backup or the Hub copy"
        )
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


@dataclass
class _Scan:
    info: dict
    info_rebuilt: bool
    meta_tables: dict[Path, pa.Table]
    data_frames: dict[Path, dict[int, int]]
    rows: list[dict]  # every readable episode row, sorted by episode index, with "_meta_file"/"_data_file"
    complete: list[dict]
    open_rows: list[dict]
    damaged_rows: list[dict]
    open_files: list[Path]  # newest files that belong to no complete episode: the open episode's
    damaged_files: list[Path]  # any other file that belongs to no complete episode
    video_keys: list[str]
    altered: dict[Path, str] = field(default_factory=dict)  # sealed files whose checksum no longer matches


def _video_path(root: Path, info: dict, row: dict, vk: str) -> Path:
    return root / info["video_path"].format(video_key=vk, chunk_index=row[f"videos/{vk}/chunk_index"],
                                            file_index=row[f"videos/{vk}/file_index"])


def _scan(root: Path) -> _Scan:
    info = _load_json(root / INFO)
    info_rebuilt = info is None
    if info is None:
        info = _rebuild_info(root)
    video_keys = [k for k, ft in info["features"].items() if ft["dtype"] == "video"]

    # Sealed files whose bytes changed since they were sealed: damage, read as if unreadable (never trusted).
    altered = checksums.mismatched(root)
    sealed = set(checksums.read_manifest(root))
    meta_tables: dict[Path, pa.Table] = {}
    bad: list[Path] = []
    for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        table = None if path in altered else _read_table(path)
        if table is None:
            bad.append(path)
        else:
            meta_tables[path] = table
    rows: list[dict] = []
    for path, table in meta_tables.items():
        for row in table.to_pylist():
            row["_meta_file"] = path
            row["_data_file"] = root / info["data_path"].format(chunk_index=row["data/chunk_index"],
                                                                file_index=row["data/file_index"])
            rows.append(row)
    rows.sort(key=lambda r: r["episode_index"])

    data_frames: dict[Path, dict[int, int]] = {}
    for path in sorted((root / "data").glob("*/*.parquet")):
        table = None if path in altered else _read_table(path)
        if table is None:
            bad.append(path)
        else:
            data_frames[path] = _frames_per_episode(table.select(["episode_index"]))

    rows_per_file = Counter(r["_data_file"] for r in rows)

    def complete(row: dict) -> bool:
        per_ep = data_frames.get(row["_data_file"])
        if per_ep is None:
            return False
        ok = per_ep.get(row["episode_index"]) == row["length"]
        # A repair killed while renumbering: the file's one episode already carries its new index.
        ok = ok or (len(per_ep) == 1 and next(iter(per_ep.values())) == row["length"]
                    and rows_per_file[row["_data_file"]] == 1)
        for vk in video_keys if ok else []:
            vpath = _video_path(root, info, row, vk)
            ok = vpath.exists() and vpath.stat().st_size > 0 and vpath not in altered
            ok = ok and _load_json_float(row.get(f"videos/{vk}/to_timestamp")) is not None
        return ok

    seen: set[int] = set()
    good, other = [], []
    for row in rows:
        if row["episode_index"] not in seen and complete(row):
            good.append(row)
            seen.add(row["episode_index"])
        else:
            other.append(row)
    last = max((r["episode_index"] for r in good), default=-1)
    beyond = [r for r in other if r["episode_index"] > last]
    if (
        len(beyond) == 1
        and beyond[0]["episode_index"] == last + 1
        and _rel(root, beyond[0]["_meta_file"]) not in sealed
    ):
        open_rows, damaged_rows = beyond, [r for r in other if r["episode_index"] <= last]
    else:
        open_rows, damaged_rows = [], other

    # Files no complete episode uses: the newest of each kind is the open episode's, the rest is damage.
    open_files, damaged_files = [], []
    groups: list[tuple[list[Path], set[Path]]] = [
        (
            sorted(set(meta_tables) | {p for p in bad if _top(root, p) == "meta"}),
            {r["_meta_file"] for r in good},
        ),
        (
            sorted(set(data_frames) | {p for p in bad if _top(root, p) == "data"}),
            {r["_data_file"] for r in good},
        ),
    ]
    for vk in video_keys:
        groups.append((sorted((root / "videos" / vk).glob("*/*.mp4")),
                       {_video_path(root, info, r, vk) for r in good}))
    for files, used in groups:
        newest_used = max((_file_key(p) for p in used), default=(-1, -1))
        unused = [p for p in files if p not in used]
        newer = [p for p in unused if _file_key(p) > newest_used]
        # a kill cannot touch sealed files
        if len(newer) <= 1 and not any(_rel(root, p) in sealed for p in newer):
            open_files += newer
            damaged_files += [p for p in unused if p not in newer]
        else:
            damaged_files += unused
    if open_rows and _rel(root, open_rows[0]["_data_file"]) in sealed:
        damaged_rows, open_rows = damaged_rows + open_rows, []
    return _Scan(
        info,
        info_rebuilt,
        meta_tables,
        data_frames,
        rows,
        good,
        open_rows,
        damaged_rows,
        open_files,
        damaged_files,
        video_keys,
        altered,
    )


def _top(root: Path, p: Path) -> str:
    return p.relative_to(root).parts[0]


def _load_json_float(value) -> float | None:
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


def _episodes_of(path: Path, scan: _Scan) -> list[int]:
    ids = {r["episode_index"] for r in scan.rows if path in (r["_meta_file"], r["_data_file"])}
    ids |= set(scan.data_frames.get(path, {}))
    return sorted(ids)


def _describe(root: Path, scan: _Scan) -> str:
    lines = [f"episode {r['episode_index']}: its metadata row is in {_rel(root, r['_meta_file'])} but its "
             f"data or video is missing or incomplete" for r in scan.damaged_rows]
    for p in scan.damaged_files:
        state = scan.altered.get(p) or (
            "unreadable" if p not in scan.meta_tables and p not in scan.data_frames and p.suffix == ".parquet"
            else "not used by any complete episode")
        eps = _episodes_of(p, scan)
        lines.append(f"{_rel(root, p)}: {state}" + (f" (episodes {eps})" if eps else ""))
    return "\n  - ".join(lines)


def repair_dataset(root: str | Path, quarantine_damaged: bool = False) -> RepairReport:
    """Remove the episode a kill left open; set anything else that is damaged aside only when asked.

    Idempotent and cheap on a healthy dataset (it reads parquet footers and one column per data file). Raises
    ``DamagedDatasetError`` (and changes nothing) when more than the open episode is affected and
    ``quarantine_damaged`` is False.
    """
    root = Path(root)
    if not (root / "meta").is_dir():
        raise FileNotFoundError(f"{root} is not a LeRobot dataset (no meta/ folder); pass the dataset's root")
    scan = _scan(root)
    if (scan.damaged_rows or scan.damaged_files) and not quarantine_damaged:
        raise DamagedDatasetError(
            f"{root} holds damage that is not the episode a kill left open; nothing was changed:\n  - "
            f"{_describe(root, scan)}\nRepair it with {FLAG}: the damaged files are moved byte for byte to "
            f"{quarantine_root(root)}/ and every intact episode is kept; or restore the files from a backup.")
    report = RepairReport()
    quarantine = Quarantine(root)

    # Leftovers of the episode in progress: staged PNG frames, temporary mp4 folders, our unrenamed temp
    # files.
    for p in [root / "images", *root.glob("tmp*"), *root.rglob(TMP_PREFIX + "*")]:
        if p.is_dir():
            shutil.rmtree(p)
            report.removed_paths.append(_rel(root, p))
        elif p.exists():
            p.unlink()
            report.removed_paths.append(_rel(root, p))

    kept_ids = {r["episode_index"] for r in scan.complete}
    set_aside = {r["episode_index"] for r in scan.damaged_rows}
    for p in scan.damaged_files:
        eps = _episodes_of(p, scan)
        set_aside |= set(eps) - kept_ids
        report.quarantined_paths.append(
            quarantine.move(p, "damaged or not used by any complete episode", eps)
        )
    for p in scan.open_files:
        p.unlink()
        report.removed_paths.append(_rel(root, p))
    open_ids = {r["episode_index"] for r in scan.open_rows}
    total_claimed = int(scan.info.get("total_episodes", 0))
    last = max(kept_ids, default=-1)
    if not open_ids and total_claimed > last + 1 and not set_aside:
        open_ids = {last + 1}  # counted by info.json, its metadata never reached disk
    report.dropped_episodes = sorted(open_ids - kept_ids)
    report.quarantined_episodes = sorted(set_aside - kept_ids)

    # New numbering: kept episodes in order, contiguous indices and frame ranges.
    kept = sorted(scan.complete, key=lambda r: r["episode_index"])
    new_rows, start = [], 0
    for i, row in enumerate(kept):
        old_i, old_from = row["episode_index"], row["dataset_from_index"]
        if old_i != i:
            report.renumbered[old_i] = i
        new = dict(row, episode_index=i, dataset_from_index=start, dataset_to_index=start + row["length"])
        _shift_index_stats(new, i, start - old_from)
        new["_old_index"], new["_old_from"] = old_i, old_from
        new_rows.append(new)
        start += row["length"]

    # Data files: drop rows of episodes not kept (copy first if they were damaged ones), renumber the rest.
    by_data: dict[Path, list[dict]] = {}
    for r in new_rows:
        by_data.setdefault(r["_data_file"], []).append(r)
    for path, rs in by_data.items():
        per_ep = scan.data_frames[path]
        extra = set(per_ep) - {r["_old_index"] for r in rs}
        if len(per_ep) == 1 and len(rs) == 1:
            extra = set()  # the one episode of the file (maybe already renumbered by an interrupted repair)
        moved = any(
            r["episode_index"] != r["_old_index"] or r["dataset_from_index"] != r["_old_from"] for r in rs
        )
        if not extra and not moved and _indices_match(path, rs):
            continue
        if extra - open_ids:
            report.quarantined_paths.append(quarantine.copy(path, "held episodes that were set aside",
                                                            sorted(extra - open_ids)))
        _rewrite_data(path, rs, single=len(per_ep) == 1 and len(rs) == 1, root=root)
        report.rewritten.append(_rel(root, path))

    kill_point("repair.data_rewritten")  # data renumbered, episode metadata not yet: a rerun finishes the job

    # Episode metadata files: the kept rows with their new numbers (originals with set-aside rows copied
    # first).
    by_meta: dict[Path, list[dict]] = {}
    for r in new_rows:
        by_meta.setdefault(r["_meta_file"], []).append(r)
    for path, table in scan.meta_tables.items():
        if path in scan.damaged_files or path in scan.open_files:
            continue
        rs = by_meta.get(path, [])
        old = table.column("episode_index").to_pylist()
        if [r["_old_index"] for r in rs] == old and not any(
            r["episode_index"] != r["_old_index"] or r["dataset_from_index"] != r["_old_from"] for r in rs
        ):
            continue
        dropped = set(old) - {r["_old_index"] for r in rs}
        if dropped - open_ids:
            report.quarantined_paths.append(quarantine.copy(path, "held episodes that were set aside",
                                                            sorted(dropped - open_ids)))
        if rs:
            clean = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rs]
            atomic_write_parquet(path, pa.Table.from_pylist(clean, schema=table.schema),
                                 before_replace=checksums.rewrite_hook(root))
            report.rewritten.append(_rel(root, path))
        elif dropped <= open_ids:
            path.unlink()
            report.removed_paths.append(_rel(root, path))
        else:
            report.quarantined_paths.append(quarantine.move(path, "held only episodes that were set aside",
                                                            sorted(dropped)))

    # Tasks: rebuild from the episodes if the file was cut short (its bytes are kept aside).
    if (root / TASKS).exists() and _read_table(root / TASKS) is None:
        report.quarantined_paths.append(
            quarantine.move(root / TASKS, "unreadable; rebuilt from the episodes")
        )
    if not (root / TASKS).exists() and kept:
        names: list[str] = []
        for r in kept:
            names += [t for t in r["tasks"] if t not in names]
        frame = pd.DataFrame({"task_index": range(len(names))}, index=pd.Index(names, name="task"))
        atomic_write(root / TASKS, lambda tmp: frame.to_parquet(tmp))
        report.rewritten.append(TASKS)
    num_tasks = len(pd.read_parquet(root / TASKS)) if (root / TASKS).exists() else 0

    report.kept_episodes = len(kept)
    report.kept_frames = int(sum(r["length"] for r in kept))
    stats_ok = _load_json(root / STATS) is not None or not kept
    if scan.info_rebuilt and (root / INFO).exists():
        report.quarantined_paths.append(
            quarantine.copy(root / INFO, "unreadable; rebuilt from meta/reboot.json")
        )
    if (root / STATS).exists() and _load_json(root / STATS) is None:
        report.quarantined_paths.append(quarantine.copy(root / STATS, "unreadable; recomputed"))
    stale = (scan.info.get("total_episodes") != report.kept_episodes
             or scan.info.get("total_frames") != report.kept_frames)
    if report.changed or stale or not stats_ok or scan.info_rebuilt:
        from lerobot.datasets.compute_stats import aggregate_stats
        from lerobot.datasets.io_utils import serialize_dict

        info = dict(scan.info, total_episodes=report.kept_episodes, total_frames=report.kept_frames,
                    total_tasks=num_tasks, splits={"train": f"0:{report.kept_episodes}"})
        atomic_write_json(root / INFO, info)
        if kept:
            stats = aggregate_stats([_episode_stats(r) for r in new_rows])
            atomic_write_json(root / STATS, serialize_dict(stats))
        elif (root / STATS).exists():
            (root / STATS).unlink()
        report.rewritten += [INFO, STATS]
    if quarantine.folder is not None:
        report.quarantine_dir = str(quarantine.folder)
        quarantine.write_manifest(quarantined_episodes=report.quarantined_episodes,
                                  renumbered={str(k): v for k, v in report.renumbered.items()})
    # The manifest follows: rewritten files keep only their new digest, removed and set-aside ones go, and
    # sealed files it does not list yet (a dataset written before checksums, an episode sealed just before a
    # kill) join.
    touched = {*report.rewritten, *report.removed_paths, *(_rel(root, p) for p in scan.damaged_files),
               *(_rel(root, p) for p in scan.open_files)}
    checksums.settle(root, sorted(touched))
    # an entry a kill left for a file already set aside (the slot may be reused)
    checksums.forget_missing(root)
    checksums.record_new(root)
    if report.changed:
        log.warning("repaired %s: %s", root, report.summary())
    return report


def _shift_index_stats(row: dict, new_index: int, delta: int) -> None:
    """Per-episode stats of the `episode_index` / `index` columns after renumbering."""
    for key, value in list(row.items()):
        if value is None or not key.startswith(("stats/episode_index/", "stats/index/")):
            continue
        stat = key.rsplit("/", 1)[1]
        if stat in ("std", "count"):
            continue
        arr = np.asarray(value)
        row[key] = (
            np.full_like(arr, new_index) if key.startswith("stats/episode_index/") else arr + delta
        ).tolist()


def _indices_match(path: Path, rows: list[dict]) -> bool:
    table = pq.read_table(path, columns=["episode_index", "index"])
    ep, idx = table.column("episode_index").to_numpy(), table.column("index").to_numpy()
    for r in rows:
        sel = idx[ep == r["episode_index"]]
        if len(sel) != r["length"] or (len(sel) and int(sel[0]) != r["dataset_from_index"]):
            return False
    return True


def _rewrite_data(path: Path, rows: list[dict], single: bool, root: Path) -> None:
    """Keep the rows of `rows`' episodes, with their new episode index and global frame index."""
    table = pq.read_table(path)
    ep = table.column("episode_index").to_numpy()
    if single:
        ep = np.full_like(ep, rows[0]["_old_index"])
    keep = np.isin(ep, [r["_old_index"] for r in rows])
    table, ep = table.filter(pa.array(keep)), ep[keep]
    new_ep = np.empty_like(ep)
    new_idx = np.empty(len(ep), np.int64)
    frame = table.column("frame_index").to_numpy()
    for r in rows:
        sel = ep == r["_old_index"]
        new_ep[sel] = r["episode_index"]
        new_idx[sel] = r["dataset_from_index"] + frame[sel]
    for name, values in (("episode_index", new_ep), ("index", new_idx)):
        i = table.schema.get_field_index(name)
        table = table.set_column(i, table.schema.field(i), pa.array(values, type=table.schema.field(i).type))
    atomic_write_parquet(path, table, before_replace=checksums.rewrite_hook(root))


def main(argv: list[str] | None = None) -> None:
    """`python -m reboot_lerobot.data.repair ROOT [--quarantine-damaged]`"""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("root")
    parser.add_argument("--quarantine-damaged", action="store_true",
                        help="move damaged files to <root>.quarantine/ and keep every intact episode")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    report = repair_dataset(args.root, quarantine_damaged=args.quarantine_damaged)
    print(report.summary() if report.changed else f"{args.root}: nothing to repair")


if __name__ == "__main__":
    main()
