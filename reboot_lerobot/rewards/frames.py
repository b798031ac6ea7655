"""Frames of LeRobot datasets (local roots or Hub repo ids) for offline VICE training, split by episode."""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from reboot_lerobot.data.reader import read_columns, read_frames, resolve_root
from reboot_lerobot.data.schemas import IMAGE_PREFIX

SUCCESS_KEY = "next.success"


@dataclass
class DatasetRef:
    """A LeRobot dataset: `root` (local folder) or `repo_id` (under $HF_LEROBOT_HOME or the Hub cache)."""

    repo_id: str | None = None
    root: str | None = None
    revision: str | None = None  # a Hub branch, tag or commit of `repo_id` (None: the `v3.0` tag)

    @property
    def name(self) -> str:
        return self.root or self.repo_id or "<unset>"


@dataclass
class FrameSplit:
    train: dict[str, np.ndarray]
    heldout: dict[str, np.ndarray]
    train_episodes: list[int]
    heldout_episodes: list[int]

    def __len__(self) -> int:
        return len(next(iter(self.train.values())))


def index_table(root: Path) -> pa.Table:
    """The rows' index, episode, frame and (where stored) success columns, in index order."""
    return read_columns(root, ["index", "episode_index", "frame_index", SUCCESS_KEY])


def _near_success(table: pa.Table) -> np.ndarray:
    """Rows whose observation may show a success: `next.success` of row t is about o_{t+1}, so flag t and
    t+1."""
    if SUCCESS_KEY not in table.column_names:
        return np.zeros(len(table), bool)
    s = np.asarray(table.column(SUCCESS_KEY).to_numpy(zero_copy_only=False), bool).reshape(-1)
    ep = table.column("episode_index").to_numpy()
    flag = s.copy()
    flag[1:] |= s[:-1] & (ep[1:] == ep[:-1])
    return flag


def image_shape(ref: DatasetRef, key: str) -> tuple[int, int]:
    from lerobot.datasets.io_utils import load_info

    info = load_info(resolve_root(ref)).to_dict()
    if key not in info["features"]:
        cams = sorted(k for k in info["features"] if k.startswith(IMAGE_PREFIX))
        raise KeyError(f"dataset {ref.name!r} has no {key!r}; its cameras are {cams}")
    h, w, _ = info["features"][key]["shape"]
    return int(h), int(w)


def load_split(
    ref: DatasetRef,
    keys: list[str],
    holdout_fraction: float,
    rng: np.random.Generator,
    max_frames: int | None = None,
    exclude_successes: bool = False,
    workers: int = 2,
) -> FrameSplit:
    """Images (uint8 CHW) of a dataset, split into training and held-out frames by whole episodes.

    With one episode the split falls back to random frames. `exclude_successes` drops frames near a
    `next.success` flag (for negatives). `max_frames` subsamples uniformly before decoding.
    """
    from lerobot.datasets.io_utils import load_info

    if not 0.0 < holdout_fraction < 1.0:
        raise ValueError(f"holdout_fraction={holdout_fraction} must be in (0, 1)")
    root = resolve_root(ref)
    info = load_info(root).to_dict()
    missing = [k for k in keys if k not in info["features"]]
    if missing:
        cams = sorted(k for k in info["features"] if k.startswith(IMAGE_PREFIX))
        raise KeyError(f"dataset {ref.name!r} has no {missing}; its cameras are {cams} (set --cameras)")
    table = index_table(root)
    rows = np.arange(len(table))
    if exclude_successes:
        rows = rows[~_near_success(table)]
    if max_frames is not None and len(rows) > max_frames:
        rows = np.sort(rng.choice(rows, size=max_frames, replace=False))
    if len(rows) < 2:
        raise ValueError(f"dataset {ref.name!r} has {len(rows)} usable frames; VICE needs at least 2")
    ep = table.column("episode_index").to_numpy()[rows]
    episodes = np.unique(ep)
    if len(episodes) >= 2:
        n_held = min(len(episodes) - 1, max(1, round(holdout_fraction * len(episodes))))
        held_eps = np.sort(rng.choice(episodes, size=n_held, replace=False))
        held = np.isin(ep, held_eps)
    else:
        held_eps = episodes
        held = np.zeros(len(rows), bool)
        held[rng.choice(len(rows), size=max(1, round(holdout_fraction * len(rows))), replace=False)] = True
    frames = read_frames(root, info, table, rows, keys, workers)
    return FrameSplit(
        train={k: v[~held] for k, v in frames.items()},
        heldout={k: v[held] for k, v in frames.items()},
        train_episodes=sorted(int(e) for e in set(episodes) - set(held_eps.tolist())) or [int(episodes[0])],
        heldout_episodes=[int(e) for e in held_eps],
    )


def concat_splits(splits: list[FrameSplit]) -> FrameSplit:
    keys = list(splits[0].train)
    return FrameSplit(
        train={k: np.concatenate([s.train[k] for s in splits]) for k in keys},
        heldout={k: np.concatenate([s.heldout[k] for s in splits]) for k in keys},
        train_episodes=[e for s in splits for e in s.train_episodes],
        heldout_episodes=[e for s in splits for e in s.heldout_episodes],
    )
