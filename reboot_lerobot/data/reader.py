"""The fast dataset reader: where a LeRobot dataset lives (`resolve_root`), its columns in index order
(`read_columns`), its transitions, and the observation arrays of chosen rows (`read_frames`, `load_frames`).

LeRobot's ``LeRobotDataset[i]`` decodes one row at a time; here the parquet columns are read with pyarrow
directly and only the wanted rows' frames are decoded, with OpenCV in a thread pool (``cv2.imdecode`` releases
the GIL); video datasets are decoded file by file with PyAV. Prior loading (`prior.py`), the reward freezer,
VICE's frame loader and the experiment statistics all read datasets through this module.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.readable import check_dataset_meta


@dataclass
class DatasetSource:
    """A LeRobot dataset by local `root` or Hub `repo_id` (under $HF_LEROBOT_HOME or the Hub cache)."""

    repo_id: str | None = None
    root: str | None = None
    revision: str | None = None

    @property
    def name(self) -> str:
        return self.root or self.repo_id or "<unset>"


def resolve_root(source) -> Path:
    """Local root of a source (anything with ``repo_id``, ``root`` and optionally ``revision``, e.g. a
    ``PriorSource``): ``root`` as given, else ``$HF_LEROBOT_HOME/<repo_id>``, else the Hub (downloaded into,
    or offline read from, LeRobot's Hub cache; the revision is resolved as LeRobot does, see ``hub_fetch``).

    A failure raises ``HubDatasetError`` naming the dataset, the revision and the fix."""
    if source.root:
        root = Path(source.root)
        if not (root / "meta" / "info.json").exists():
            raise FileNotFoundError(f"prior source root={root} is not a LeRobot dataset (no meta/info.json); "
                                    "pass the folder that holds meta/ and data/")
        check_dataset_meta(root)  # a damaged metadata file is named, not a bare JSON/Arrow error
        return root
    if not source.repo_id:
        raise ValueError("a prior source needs repo_id (Hub dataset) or root (local folder); both are empty")
    from lerobot.utils.constants import HF_LEROBOT_HOME, HF_LEROBOT_HUB_CACHE

    local = HF_LEROBOT_HOME / source.repo_id
    if (local / "meta" / "info.json").exists():
        check_dataset_meta(local)
        return local
    from reboot_lerobot.data.hub_errors import DatasetNotCachedError
    from reboot_lerobot.data.hub_fetch import download_dataset

    try:
        path = download_dataset(source.repo_id, getattr(source, "revision", None))
    except DatasetNotCachedError as exc:
        raise DatasetNotCachedError(
            f"{exc} (it is neither at {local} nor in the Hub cache {HF_LEROBOT_HUB_CACHE})"
        ) from exc
    check_dataset_meta(path)
    return path


def data_files(root: Path) -> list[Path]:
    """Data files in global-index order (each file holds a contiguous, ascending run of rows)."""
    files = list((root / "data").glob("*/*.parquet"))
    if not files:
        raise FileNotFoundError(f"{root}/data holds no parquet files; the dataset is empty or not downloaded")
    first = {f: pc.min(pq.read_table(f, columns=["index"]).column("index")).as_py() for f in files}
    return sorted(files, key=lambda f: first[f])


def read_columns(root: Path, columns: list[str]) -> pa.Table:
    files = data_files(root)
    schema_names = set(pq.read_schema(files[0]).names)
    cols = [c for c in columns if c in schema_names]
    table = pa.concat_tables([pq.read_table(f, columns=cols) for f in files])
    order = pc.sort_indices(table, sort_keys=[("index", "ascending")])
    if not np.array_equal(order.to_numpy(), np.arange(len(table))):
        raise ValueError(f"{root}/data rows are not in index order; the dataset is damaged (re-export it)")
    return table


def transitions(table: pa.Table) -> tuple[np.ndarray, np.ndarray]:
    """Rows that start a transition, and the row of their next observation."""
    ep = table.column("episode_index").to_numpy()
    n = len(ep)
    same_next = np.zeros(n, bool)
    same_next[:-1] = ep[1:] == ep[:-1]
    if S.IS_FINAL_OBS in table.column_names:
        starts = np.flatnonzero(~table.column(S.IS_FINAL_OBS).to_numpy(zero_copy_only=False) & same_next)
    else:  # a stock dataset without final rows: the last row of each episode has no next observation
        starts = np.flatnonzero(same_next)
    return starts, starts + 1


def _decode_png(blob: bytes) -> np.ndarray:
    import cv2

    img = cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError("a stored PNG frame could not be decoded; the dataset file is damaged")
    return img[:, :, ::-1].transpose(2, 0, 1)  # BGR HWC -> RGB CHW


def _decode_images(blobs: list[bytes], out: np.ndarray, workers: int) -> None:
    def work(span: tuple[int, int]) -> None:
        for i in range(*span):
            img = _decode_png(blobs[i])
            if img.shape != out.shape[1:]:
                raise ValueError(
                    f"a stored frame decodes to {img.shape[1:]}x{img.shape[0]} (HxWxC), the dataset's "
                    f"info.json declares {out.shape[2:]}x{out.shape[1]}"
                )
            out[i] = img

    n = len(blobs)
    step = max(1, -(-n // (workers * 4)))
    spans = [(i, min(n, i + step)) for i in range(0, n, step)]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        list(pool.map(work, spans))


def _decode_video_rows(root: Path, info: dict, key: str, rows: np.ndarray, ep_of_row: np.ndarray,
                       frame_in_ep: np.ndarray, out: np.ndarray) -> None:
    """Decode each mp4 once (PyAV) and copy the frames of the wanted rows."""
    import av
    from lerobot.datasets.io_utils import load_episodes

    episodes = load_episodes(root).to_pandas().set_index("episode_index")
    fps = info["fps"]
    by_file: dict[Path, list[int]] = {}
    for j, ep in enumerate(ep_of_row[rows]):
        e = episodes.loc[int(ep)]
        path = root / info["video_path"].format(
            video_key=key,
            chunk_index=int(e[f"videos/{key}/chunk_index"]),
            file_index=int(e[f"videos/{key}/file_index"]),
        )
        by_file.setdefault(path, []).append(j)
    for path, js in by_file.items():
        wanted: dict[int, list[int]] = {}
        for j in js:
            e = episodes.loc[int(ep_of_row[rows[j]])]
            f = int(round(float(e[f"videos/{key}/from_timestamp"]) * fps)) + int(frame_in_ep[rows[j]])
            wanted.setdefault(f, []).append(j)
        last = max(wanted)
        with av.open(str(path)) as container:
            for i, frame in enumerate(container.decode(video=0)):
                if i in wanted:
                    img = frame.to_ndarray(format="rgb24").transpose(2, 0, 1)
                    for j in wanted[i]:
                        out[j] = img
                if i >= last:
                    break
        missing = set(wanted) - set(range(last + 1))
        if missing:
            raise ValueError(f"{path} has fewer frames than its episodes index; the video is truncated")


def read_frames(root: Path, info: dict, table: pa.Table, frames: np.ndarray, keys: Sequence[str],
                workers: int = 2) -> dict[str, np.ndarray]:
    """Observation arrays of dataset rows ``frames`` (sorted): vectors float32, images uint8 CHW.

    ``table`` holds at least the ``episode_index`` and ``frame_index`` columns of every row, in index order.
    Only the data files that hold wanted rows are read, one at a time (peak memory: one file's PNG bytes).
    """
    feats = info["features"]
    vec_keys = [k for k in keys if feats[k]["dtype"] not in ("image", "video")]
    png_keys = [k for k in keys if feats[k]["dtype"] == "image"]
    vid_keys = [k for k in keys if feats[k]["dtype"] == "video"]
    out: dict[str, np.ndarray] = {}
    vec_parts: dict[str, list[np.ndarray]] = {k: [] for k in vec_keys}
    blobs: dict[str, list[bytes]] = {k: [] for k in png_keys}
    start = 0
    for f in data_files(root):
        n = pq.ParquetFile(f).metadata.num_rows
        sel = frames[(frames >= start) & (frames < start + n)] - start
        start += n
        if not len(sel) or not (vec_keys or png_keys):
            continue
        part = pq.read_table(f, columns=vec_keys + png_keys).take(pa.array(sel))
        for k in vec_keys:
            vec_parts[k].append(np.stack(part.column(k).to_numpy(zero_copy_only=False)).astype(np.float32))
        for k in png_keys:
            blobs[k] += pc.struct_field(part.column(k), "bytes").to_pylist()
    for k in vec_keys:
        out[k] = (np.concatenate(vec_parts[k]) if vec_parts[k]
                  else np.zeros((0, feats[k]["shape"][0]), np.float32))
    ep_of_row = table.column("episode_index").to_numpy()
    frame_in_ep = table.column("frame_index").to_numpy()
    for k in png_keys + vid_keys:
        h, w, c = feats[k]["shape"]
        arr = np.empty((len(frames), c, h, w), np.uint8)
        if k in vid_keys:
            _decode_video_rows(root, info, k, frames, ep_of_row, frame_in_ep, arr)
        else:
            try:
                _decode_images(blobs.pop(k), arr, workers)
            except ValueError as e:
                raise ValueError(f"dataset {root}: feature {k!r}: {e}") from e
        out[k] = arr
    return {k: out[k] for k in keys}


def load_frames(repo_id: str | None = None, root: str | Path | None = None, keys: Sequence[str] | None = None,
                workers: int = 2, revision: str | None = None) -> dict[str, np.ndarray]:
    """Every frame of a dataset (e.g. a goal-image set) as observation arrays, images uint8 CHW.

    ``keys=None``: every ``observation.*`` feature.
    """
    from lerobot.datasets.io_utils import load_info

    src = DatasetSource(repo_id=repo_id, root=str(root) if root is not None else None, revision=revision)
    path = resolve_root(src)
    info = load_info(path).to_dict()
    feats = info["features"]
    keys = list(keys) if keys is not None else [k for k in feats if k.startswith("observation.")]
    missing = [k for k in keys if k not in feats]
    if missing:
        raise KeyError(
            f"dataset {src.name!r} has no {missing}; it has {sorted(k for k in feats if '.' in k)}"
        )
    table = read_columns(path, ["index", "episode_index", "frame_index"])
    return read_frames(path, info, table, np.arange(len(table)), keys, workers)
