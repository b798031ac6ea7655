"""Prior data for buffer initialisation: earlier tasks' replay datasets, checked, subsampled and decoded fast.

LeRobot's ``ReplayBuffer.from_lerobot_dataset`` goes through ``ds[i]`` and ``ds[i + 1]`` per transition (~170
transitions/s on 2 CPU cores), about 6 minutes for the paper's 60k. Here the parquet columns are read with
pyarrow directly, the transitions are subsampled *before* any image is decoded, and only the frames those
transitions touch are decoded, with OpenCV in a thread pool (``cv2.imdecode`` releases the GIL). Video datasets
are decoded file by file with PyAV. Frames are stored once; transitions index into them (docs/interfaces.md).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.meta import read_reboot_meta
from reboot_lerobot.hand.features import CAMERAS, IN_HAND_ACTION_DIM, STATE_DIM

CONTROL_HZ = 10  # the hand's control rate (reboot_lerobot.sim.simulator.CONTROL_HZ)

log = logging.getLogger(__name__)


@dataclass
class PriorSource:
    """One prior dataset: a Hub ``repo_id`` (read from the Hub cache) or a local ``root``.

    ``relabel=True``: same object as the current task, so the live classifier relabels its rows.
    ``relabel=False``: another object; its frozen rewards (``reboot-freeze-rewards``) are kept.
    """

    repo_id: str | None = None
    root: str | None = None
    relabel: bool = False
    revision: str | None = None
    num_transitions: int | None = None  # drawn uniformly from this source alone (None: all, or the pooled draw)

    @property
    def name(self) -> str:
        return self.repo_id or str(self.root)


@dataclass
class PriorSpec:
    """What the current task's buffers expect; prior sources must match it."""

    cameras: tuple[str, ...] = CAMERAS
    image_size: int = 128
    state_dim: int = STATE_DIM
    action_dim: int = IN_HAND_ACTION_DIM
    fps: int = 10
    include_env_state: bool = False

    @classmethod
    def from_features(cls, features: dict, fps: int) -> PriorSpec:
        cams = S.camera_names(features)
        sizes = {tuple(features[S.image_key(c)]["shape"][:2]) for c in cams}
        if len(sizes) > 1:
            raise ValueError(f"cameras have different image sizes {sizes}; the buffers need one square size")
        (h, w), = sizes or {(0, 0)}
        return cls(cameras=cams, image_size=int(h), state_dim=int(features[S.STATE]["shape"][0]),
                   action_dim=int(features[S.ACTION]["shape"][0]), fps=int(fps),
                   include_env_state=S.ENV_STATE in features)


@dataclass
class PriorData:
    """Prior transitions; frames once in ``observations``, transitions as row indices into them."""

    observations: dict[str, np.ndarray]
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    obs_index: np.ndarray
    next_obs_index: np.ndarray
    relabel: np.ndarray
    source: np.ndarray
    source_names: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    @property
    def num_frames(self) -> int:
        return int(next(iter(self.observations.values())).shape[0]) if self.observations else 0

    def batch(self, idx: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Observation and next-observation batches of transitions ``idx`` (uint8 CHW images)."""
        obs = {k: v[self.obs_index[idx]] for k, v in self.observations.items()}
        nxt = {k: v[self.next_obs_index[idx]] for k, v in self.observations.items()}
        return obs, nxt


def resolve_root(source: PriorSource) -> Path:
    """Local root of a source: ``root`` as given, else ``$HF_LEROBOT_HOME/<repo_id>``, else the Hub cache."""
    if source.root:
        root = Path(source.root)
        if not (root / "meta" / "info.json").exists():
            raise FileNotFoundError(f"prior source root={root} is not a LeRobot dataset (no meta/info.json); "
                                    "pass the folder that holds meta/ and data/")
        return root
    if not source.repo_id:
        raise ValueError("a prior source needs repo_id (Hub dataset) or root (local folder); both are empty")
    from lerobot.utils.constants import HF_LEROBOT_HOME, HF_LEROBOT_HUB_CACHE

    local = HF_LEROBOT_HOME / source.repo_id
    if (local / "meta" / "info.json").exists():
        return local
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import LocalEntryNotFoundError
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION

    try:
        return Path(snapshot_download(source.repo_id, repo_type="dataset",
                                      revision=source.revision or CODEBASE_VERSION, cache_dir=HF_LEROBOT_HUB_CACHE,
                                      local_files_only=os.environ.get("HF_HUB_OFFLINE", "0") not in ("0", "")))
    except (LocalEntryNotFoundError, FileNotFoundError) as exc:
        raise FileNotFoundError(
            f"prior dataset {source.repo_id!r} is neither at {local} nor in the Hub cache {HF_LEROBOT_HUB_CACHE}; "
            "download it once online (LeRobotDataset(repo_id)) or pass root=<local folder>") from exc


def check_compatible(name: str, info: dict, spec: PriorSpec) -> None:
    """Raise one error listing every way the dataset ``info`` differs from ``spec``, with the fix."""
    feats = info["features"]
    problems = []
    cams = S.camera_names(feats)
    if set(cams) != set(spec.cameras):
        problems.append(f"cameras {sorted(cams)} != expected {sorted(spec.cameras)} (record the prior task with "
                        "the same cameras, or set the current task's cameras to match)")
    for cam in set(cams) & set(spec.cameras):
        h, w = feats[S.image_key(cam)]["shape"][:2]
        if (h, w) != (spec.image_size, spec.image_size):
            problems.append(f"camera {cam!r} is {h}x{w}, expected {spec.image_size}x{spec.image_size} (set "
                            f"image_size={h} for the current task, or re-record/resize the prior dataset)")
    for key, want, label in ((S.STATE, spec.state_dim, "state"), (S.ACTION, spec.action_dim, "action")):
        if key not in feats:
            problems.append(f"no {key!r} feature (a replay dataset needs one; write it with ReplayWriter)")
        elif feats[key]["shape"][0] != want:
            problems.append(f"{label} dim {feats[key]['shape'][0]} != expected {want} ({key}; in-hand replay uses "
                            f"{IN_HAND_ACTION_DIM}-D actions and {STATE_DIM}-D state)")
    if info["fps"] != spec.fps:
        problems.append(f"fps {info['fps']} != expected {spec.fps} (prior data must come from the same control "
                        "rate; re-record at the current fps)")
    if spec.include_env_state and S.ENV_STATE not in feats:
        problems.append(f"no {S.ENV_STATE!r} (the current task asks for the object state; set "
                        "include_env_state=False or use sim data recorded with it)")
    if S.REWARD not in feats:
        problems.append(f"no {S.REWARD!r} column (not a replay dataset; goal images and reset demos are not prior data)")
    if problems:
        raise ValueError(f"prior dataset {name!r} is incompatible with the current task:\n  - "
                         + "\n  - ".join(problems))


_ARROW = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(), "int32": pa.int32(),
          "bool": pa.bool_()}


def check_data_matches_info(name: str, root: Path, info: dict) -> None:
    """Every data file's columns have the dtype and size `meta/info.json` declares; the error names the dataset,
    the feature and the file (a dataset whose files were replaced or edited by hand)."""
    problems = []
    for f in _data_files(root):
        schema = pq.read_schema(f)
        for key, ft in info["features"].items():
            if ft["dtype"] in ("video", "string", "language") or key in ("timestamp",):
                continue
            rel = f.relative_to(root)
            if key not in schema.names:
                problems.append(f"{key}: missing from {rel}")
                continue
            typ = schema.field(key).type
            if ft["dtype"] == "image":
                if not pa.types.is_struct(typ):
                    problems.append(f"{key}: {rel} holds {typ}, info.json declares an image")
                continue
            want, shape = _ARROW.get(ft["dtype"]), tuple(ft["shape"])
            size = int(np.prod(shape))
            if pa.types.is_fixed_size_list(typ):
                got, n = typ.value_type, typ.list_size
            elif pa.types.is_list(typ) or pa.types.is_large_list(typ):
                got, n = typ.value_type, None
            else:
                got, n = typ, 1
            if (want is not None and got != want) or (n is not None and n != size):
                problems.append(f"{key}: {rel} holds {typ}, info.json declares {ft['dtype']} {list(shape)}")
    if problems:
        raise ValueError(f"prior dataset {name!r} ({root}) disagrees with its meta/info.json:\n  - "
                         + "\n  - ".join(problems[:20]) + "\nre-export the dataset or restore its files")


def _check_finite(name: str, what: str, values: np.ndarray) -> None:
    if values.dtype.kind == "f":
        bad = ~np.isfinite(values.reshape(len(values), -1)).all(axis=1)
        if bad.any():
            raise ValueError(f"prior dataset {name!r}: {what} is NaN or inf in {int(bad.sum())} of {len(bad)} rows "
                             f"(first at row {int(np.flatnonzero(bad)[0])} of those loaded); non-finite data would "
                             "turn every weight NaN. Fix or drop those episodes, or leave this dataset out")


def _data_files(root: Path) -> list[Path]:
    """Data files in global-index order (each file holds a contiguous, ascending run of rows)."""
    files = list((root / "data").glob("*/*.parquet"))
    if not files:
        raise FileNotFoundError(f"{root}/data holds no parquet files; the dataset is empty or not downloaded")
    first = {f: pc.min(pq.read_table(f, columns=["index"]).column("index")).as_py() for f in files}
    return sorted(files, key=lambda f: first[f])


def _read_columns(root: Path, columns: list[str]) -> pa.Table:
    files = _data_files(root)
    schema_names = set(pq.read_schema(files[0]).names)
    cols = [c for c in columns if c in schema_names]
    table = pa.concat_tables([pq.read_table(f, columns=cols) for f in files])
    order = pc.sort_indices(table, sort_keys=[("index", "ascending")])
    if not np.array_equal(order.to_numpy(), np.arange(len(table))):
        raise ValueError(f"{root}/data rows are not in index order; the dataset is damaged (re-export it)")
    return table


def _transitions(table: pa.Table) -> tuple[np.ndarray, np.ndarray]:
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
                raise ValueError(f"a stored frame decodes to {img.shape[1:]}x{img.shape[0]} (HxWxC), the dataset's "
                                 f"info.json declares {out.shape[2:]}x{out.shape[1]}")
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
        path = root / info["video_path"].format(video_key=key, chunk_index=int(e[f"videos/{key}/chunk_index"]),
                                                file_index=int(e[f"videos/{key}/file_index"]))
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


@dataclass
class _Loaded:
    table: pa.Table
    starts: np.ndarray
    info: dict
    root: Path


def _open_source(src: PriorSource, spec: PriorSpec) -> _Loaded:
    from lerobot.datasets.io_utils import load_info

    root = resolve_root(src)
    info = load_info(root).to_dict()
    check_compatible(src.name, info, spec)
    check_data_matches_info(src.name, root, info)
    cols = ["index", "episode_index", "frame_index", S.ACTION, S.REWARD, S.DONE, S.TRUNCATED, S.IS_FINAL_OBS,
            S.REWARD_SOURCE]
    table = _read_columns(root, cols)
    starts, _ = _transitions(table)
    if not src.relabel:
        meta = read_reboot_meta(root)
        if S.REWARD_SOURCE in table.column_names:
            codes = table.column(S.REWARD_SOURCE).to_numpy()[starts]
            ok = np.isin(codes, [int(S.RewardSource.VICE_FROZEN), int(S.RewardSource.ENV)])
        else:
            ok = np.full(len(starts), "reward_provenance" in meta)
        if not ok.all():
            raise ValueError(f"prior dataset {src.name!r} has relabel=False (another object: keep its rewards) but "
                             f"{int((~ok).sum())} of its {len(ok)} transitions carry no frozen reward; run "
                             "`reboot-freeze-rewards` on it with its own task's classifier, or set relabel=True "
                             "if it is the same object")
    return _Loaded(table, starts, info, root)


def load_prior(sources: Sequence[PriorSource | dict], expected: PriorSpec | dict,
               num_transitions: int | None = None, rng: np.random.Generator | int | None = None,
               num_workers: int | None = None, fps: int | None = None) -> PriorData:
    """Load, check and uniformly subsample prior transitions from one or more datasets.

    ``expected`` is a ``PriorSpec`` or a features dict (then ``fps`` defaults to the hand's 10 Hz). A source's
    own ``num_transitions`` draws that many from it first; the call's ``num_transitions`` then draws uniformly
    without replacement over all sources pooled (``None``: keep everything).
    """
    if isinstance(expected, dict):
        expected = PriorSpec.from_features(expected, CONTROL_HZ if fps is None else fps)
    if not sources:
        raise ValueError("load_prior needs at least one source (PriorSource(repo_id=...) or root=...)")
    srcs = [s if isinstance(s, PriorSource) else PriorSource(**s) for s in sources]
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    loaded = [_open_source(s, expected) for s in srcs]
    for s, x in zip(srcs, loaded):
        if s.num_transitions is not None:
            if s.num_transitions > len(x.starts):
                raise ValueError(f"prior source {s.name!r} asks for num_transitions={s.num_transitions} but holds "
                                 f"only {len(x.starts)} transitions; lower it or drop it (None keeps all)")
            x.starts = np.sort(rng.choice(x.starts, size=s.num_transitions, replace=False))
    total = sum(len(x.starts) for x in loaded)
    if num_transitions is None:
        pick = np.arange(total)
    elif num_transitions > total:
        raise ValueError(f"num_transitions={num_transitions} but the prior sources hold only {total} transitions "
                         f"({', '.join(f'{s.name}: {len(x.starts)}' for s, x in zip(srcs, loaded))}); "
                         "lower num_transitions or add sources")
    else:
        pick = np.sort(rng.choice(total, size=num_transitions, replace=False))
    offsets = np.cumsum([0] + [len(x.starts) for x in loaded])
    workers = num_workers or max(1, min(8, os.cpu_count() or 1))

    obs_parts: dict[str, list[np.ndarray]] = {}
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("act", "rew", "term", "trunc", "oi", "ni", "rel", "src")}
    frame_base = 0
    for k, (src, x) in enumerate(zip(srcs, loaded)):
        local = pick[(pick >= offsets[k]) & (pick < offsets[k + 1])] - offsets[k]
        rows = x.starts[local]
        nxt = rows + 1
        frames, inv = np.unique(np.concatenate([rows, nxt]), return_inverse=True)
        t = x.table
        # reshape: LeRobot stores a 1-D action (shape (1,)) as a scalar column
        parts["act"].append(np.stack(t.column(S.ACTION).to_numpy(zero_copy_only=False)[rows]).astype(np.float32)
                            .reshape(len(rows), expected.action_dim)
                            if len(rows) else np.zeros((0, expected.action_dim), np.float32))
        parts["rew"].append(t.column(S.REWARD).to_numpy()[rows].astype(np.float32))
        _check_finite(src.name, S.ACTION, parts["act"][-1])
        _check_finite(src.name, S.REWARD, parts["rew"][-1])
        done = t.column(S.DONE).to_numpy(zero_copy_only=False)[rows].astype(bool)
        if S.TRUNCATED in t.column_names:
            trunc = t.column(S.TRUNCATED).to_numpy(zero_copy_only=False)[rows].astype(bool)
        else:
            # A dataset without next.truncated cannot tell a time limit from a failure: its episode ends bootstrap
            # (a time limit) rather than count as drops, which the learner values below anything else.
            log.warning("prior %s has no %s column: its episode ends are treated as time limits, not failures",
                           src.name, S.TRUNCATED)
            trunc = done.copy()
        parts["term"].append(done & ~trunc)
        parts["trunc"].append(trunc)
        parts["oi"].append(frame_base + inv[: len(rows)])
        parts["ni"].append(frame_base + inv[len(rows):])
        parts["rel"].append(np.full(len(rows), src.relabel))
        parts["src"].append(np.full(len(rows), k, np.int64))
        frame_base += len(frames)
        for key, arr in _load_frames(x, frames, expected, workers).items():
            _check_finite(src.name, key, arr)
            obs_parts.setdefault(key, []).append(arr)
        log.info("prior %s: %d of %d transitions, %d frames", src.name, len(rows), len(x.starts), len(frames))

    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return PriorData(observations={k: np.concatenate(v) for k, v in obs_parts.items()}, actions=cat["act"],
                     rewards=cat["rew"], terminated=cat["term"], truncated=cat["trunc"],
                     obs_index=cat["oi"].astype(np.int64), next_obs_index=cat["ni"].astype(np.int64),
                     relabel=cat["rel"].astype(bool), source=cat["src"], source_names=[s.name for s in srcs])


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
    for f in _data_files(root):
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


def _load_frames(x: _Loaded, frames: np.ndarray, spec: PriorSpec, workers: int) -> dict[str, np.ndarray]:
    keys = [S.STATE] + ([S.ENV_STATE] if spec.include_env_state else []) + [S.image_key(c) for c in spec.cameras]
    return read_frames(x.root, x.info, x.table, frames, keys, workers)


def load_frames(repo_id: str | None = None, root: str | Path | None = None, keys: Sequence[str] | None = None,
                workers: int = 2) -> dict[str, np.ndarray]:
    """Every frame of a dataset (e.g. a goal-image set) as observation arrays, images uint8 CHW.

    ``keys=None``: every ``observation.*`` feature.
    """
    from lerobot.datasets.io_utils import load_info

    src = PriorSource(repo_id=repo_id, root=str(root) if root is not None else None)
    path = resolve_root(src)
    info = load_info(path).to_dict()
    feats = info["features"]
    keys = list(keys) if keys is not None else [k for k in feats if k.startswith("observation.")]
    missing = [k for k in keys if k not in feats]
    if missing:
        raise KeyError(f"dataset {src.name!r} has no {missing}; it has {sorted(k for k in feats if '.' in k)}")
    table = _read_columns(path, ["index", "episode_index", "frame_index"])
    return read_frames(path, info, table, np.arange(len(table)), keys, workers)
