"""Pack a dataset's per-episode files into LeRobot v3 shards, in a staging copy, for upload.

The writer seals every episode in its own data, metadata and video files (a crash loses at most the episode in
progress, ``writer.py``); on the Hub that would be two or more files per episode (~8000 for a paper-sized
replay). LeRobot v3 packs episodes into files of up to ``data_files_size_in_mb`` / ``video_files_size_in_mb``
(``chunks_size`` files per chunk folder). ``pack_dataset`` writes that layout into a new folder with the same
rotation rule as LeRobot's own ``aggregate`` (a new file when the current one plus the next source file would
reach the cap), but in one pass: data rows are copied as Arrow tables (no decode), videos are joined with
LeRobot's stream-copy ``concatenate_video_files``, and the episode index is rewritten to the new files and
timestamps. The source folder is only read. ``verify_packed`` then checks the copy with stock LeRobot.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from reboot_lerobot.data.hub_errors import HubDatasetError

ChunkFile = tuple[int, int]
# Local bookkeeping of the writer's per-episode files (their seal digests): it does not describe packed files.
_LOCAL_ONLY = {"reboot_checksums.json"}


class PackError(HubDatasetError):
    """The packed copy does not read back as the source; nothing was uploaded."""


@dataclass
class PackReport:
    episodes: int
    frames: int
    source_files: int
    packed_files: int
    files: list[str] = field(default_factory=list)  # relative paths in the packed copy


def _next(cf: ChunkFile, chunks_size: int) -> ChunkFile:
    from lerobot.datasets.utils import update_chunk_file_indices

    return update_chunk_file_indices(cf[0], cf[1], chunks_size)


def _bins(sources: list[ChunkFile], size_mb, cap_mb: float, chunks_size: int) -> dict[ChunkFile, ChunkFile]:
    """Source file -> packed file, in order; LeRobot's rule: rotate when current + next >= cap."""
    out: dict[ChunkFile, ChunkFile] = {}
    dst, used = (0, 0), None
    for src in sources:
        size = size_mb(src)
        if used is not None and used + size >= cap_mb:
            dst, used = _next(dst, chunks_size), None
        out[src] = dst
        used = size if used is None else used + size
    return out


def _episodes(root: Path) -> pa.Table:
    files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    table = pa.concat_tables([pq.read_table(f) for f in files], promote_options="default")
    return table.take(pc.sort_indices(table, sort_keys=[("episode_index", "ascending")]))


def _pairs(ep: pa.Table, prefix: str) -> list[ChunkFile]:
    c = ep.column(f"{prefix}/chunk_index").to_numpy()
    f = ep.column(f"{prefix}/file_index").to_numpy()
    return sorted({(int(a), int(b)) for a, b in zip(c, f)})


def _pack_data(src: Path, dst: Path, info: dict, ep: pa.Table) -> dict[ChunkFile, ChunkFile]:
    from lerobot.datasets.io_utils import get_parquet_file_size_in_mb

    def path(root: Path, cf: ChunkFile) -> Path:
        return root / info["data_path"].format(chunk_index=cf[0], file_index=cf[1])

    sources = _pairs(ep, "data")
    mapping = _bins(sources, lambda cf: get_parquet_file_size_in_mb(path(src, cf)),
                    float(info["data_files_size_in_mb"]), int(info["chunks_size"]))
    writer, current = None, None  # packed files fill in order: one open at a time
    try:
        for s in sources:
            table = pq.read_table(path(src, s))
            if mapping[s] != current:
                if writer is not None:
                    writer.close()
                current = mapping[s]
                path(dst, current).parent.mkdir(parents=True, exist_ok=True)
                writer = pq.ParquetWriter(path(dst, current), table.schema)
            writer.write_table(table)  # one row group per source file (per sealed episode)
    finally:
        if writer is not None:
            writer.close()
    return mapping


def _pack_videos(src: Path, dst: Path, info: dict, ep: pa.Table, key: str) -> dict[ChunkFile, tuple]:
    """Source video file -> (packed file, start offset in seconds)."""
    from lerobot.datasets.io_utils import get_file_size_in_mb
    from lerobot.datasets.video_utils import concatenate_video_files, get_video_duration_in_s

    def path(root: Path, cf: ChunkFile) -> Path:
        return root / info["video_path"].format(video_key=key, chunk_index=cf[0], file_index=cf[1])

    sources = _pairs(ep, f"videos/{key}")
    mapping = _bins(sources, lambda cf: get_file_size_in_mb(path(src, cf)),
                    float(info["video_files_size_in_mb"]), int(info["chunks_size"]))
    groups: dict[ChunkFile, list[ChunkFile]] = {}
    for s in sources:
        groups.setdefault(mapping[s], []).append(s)
    out: dict[ChunkFile, tuple] = {}
    for d, members in groups.items():
        offset = 0.0
        for s in members:
            out[s] = (d, offset)
            offset += get_video_duration_in_s(path(src, s))
        target = path(dst, d)
        target.parent.mkdir(parents=True, exist_ok=True)
        if len(members) == 1:
            shutil.copyfile(path(src, members[0]), target)
        else:
            concatenate_video_files([path(src, s) for s in members], target, compatibility_check=True)
    return out


def _set(table: pa.Table, name: str, values: np.ndarray) -> pa.Table:
    i = table.schema.get_field_index(name)
    return table.set_column(i, table.schema.field(i), pa.array(values).cast(table.schema.field(i).type))


def _rewrite_episodes(ep: pa.Table, data_map: dict, video_maps: dict[str, dict]) -> pa.Table:
    def remap(prefix: str, mapping: dict) -> tuple[np.ndarray, np.ndarray]:
        pairs = zip(
            ep.column(f"{prefix}/chunk_index").to_numpy(), ep.column(f"{prefix}/file_index").to_numpy()
        )
        new = [mapping[(int(c), int(f))] for c, f in pairs]
        return np.array([n[0] for n in new]), np.array([n[1] for n in new])

    chunk, file = remap("data", data_map)
    ep = _set(_set(ep, "data/chunk_index", chunk), "data/file_index", file)
    for key, vmap in video_maps.items():
        p = f"videos/{key}"
        pairs = list(zip(ep.column(f"{p}/chunk_index").to_numpy(), ep.column(f"{p}/file_index").to_numpy()))
        dst = [vmap[(int(c), int(f))] for c, f in pairs]
        off = np.array([d[1] for d in dst])
        ep = _set(ep, f"{p}/chunk_index", np.array([d[0][0] for d in dst]))
        ep = _set(ep, f"{p}/file_index", np.array([d[0][1] for d in dst]))
        for t in ("from_timestamp", "to_timestamp"):
            ep = _set(ep, f"{p}/{t}", ep.column(f"{p}/{t}").to_numpy() + off)
    zeros = np.zeros(len(ep), np.int64)  # the episode index is small: one file holds every row
    return _set(_set(ep, "meta/episodes/chunk_index", zeros), "meta/episodes/file_index", zeros)


def pack_dataset(src: str | Path, dst: str | Path) -> PackReport:
    """Write the LeRobot v3 packed copy of the dataset at ``src`` into the new folder ``dst``."""
    from lerobot.datasets.utils import DEFAULT_EPISODES_PATH

    src, dst = Path(src), Path(dst)
    info = json.loads((src / "meta" / "info.json").read_text())
    (dst / "meta").mkdir(parents=True)  # dst must be new: nothing of another dataset gets mixed in
    for f in (src / "meta").iterdir():  # info, stats, tasks, reboot.json: unchanged
        if f.is_file() and f.name not in _LOCAL_ONLY:
            shutil.copyfile(f, dst / "meta" / f.name)
    ep = _episodes(src)
    data_map = _pack_data(src, dst, info, ep)
    video_keys = [k for k, ft in info["features"].items() if ft["dtype"] == "video"]
    video_maps = {k: _pack_videos(src, dst, info, ep, k) for k in video_keys}
    out = dst / DEFAULT_EPISODES_PATH.format(chunk_index=0, file_index=0)
    out.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(_rewrite_episodes(ep, data_map, video_maps), out)
    files = sorted(str(p.relative_to(dst)) for p in dst.rglob("*") if p.is_file())
    n_src = len(data_map) + sum(len(m) for m in video_maps.values()) + len(_pairs(ep, "meta/episodes"))
    n_dst = (
        len(set(data_map.values())) + sum(len({d for d, _ in m.values()}) for m in video_maps.values()) + 1
    )
    return PackReport(int(info["total_episodes"]), int(info["total_frames"]), n_src, n_dst, files)


def _fail(what: str, detail: str) -> PackError:
    return PackError(
        f"packing {what} for upload failed its check ({detail}); nothing was uploaded and the local "
        "dataset is unchanged. Report this with the dataset's meta/ folder"
    )


def verify_packed(src: str | Path, dst: str | Path, repo_id: str, samples: int = 6) -> None:
    """Stock LeRobot reads the packed copy as the source: counts, rows, and a few whole frames per episode."""
    import torch
    from lerobot.datasets import LeRobotDataset

    src, dst = Path(src), Path(dst)
    a = LeRobotDataset(repo_id, root=src, video_backend="pyav")
    b = LeRobotDataset(repo_id, root=dst, video_backend="pyav")
    if (a.meta.total_episodes, a.num_frames) != (b.meta.total_episodes, b.num_frames):
        raise _fail(repo_id, f"{b.meta.total_episodes} episodes / {b.num_frames} frames, the source has "
                             f"{a.meta.total_episodes} / {a.num_frames}")
    for col in ("index", "episode_index", "frame_index"):
        if not np.array_equal(np.asarray(a.hf_dataset[col]), np.asarray(b.hf_dataset[col])):
            raise _fail(repo_id, f"column {col} differs")
    n = a.meta.total_episodes
    for e in sorted(set(np.linspace(0, n - 1, min(samples, n)).astype(int).tolist())):
        lo, hi = int(a.meta.episodes[e]["dataset_from_index"]), int(a.meta.episodes[e]["dataset_to_index"])
        for i in (lo, hi - 1):
            x, y = a[i], b[i]
            for k, v in x.items():
                same = (torch.allclose(v.float(), y[k].float(), atol=2 / 255) if isinstance(v, torch.Tensor)
                        else v == y[k])
                if not same:
                    raise _fail(repo_id, f"episode {e}, frame {i}: {k} differs")
