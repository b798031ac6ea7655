"""Prior data for buffer initialisation: earlier tasks' replay datasets, checked for compatibility,
subsampled, and read through the fast reader (`data/reader.py`).

LeRobot's ``ReplayBuffer.from_lerobot_dataset`` goes through ``ds[i]`` and ``ds[i + 1]`` per transition (~170
transitions/s on 2 CPU cores), about 6 minutes for the paper's 60k. Here the transitions are subsampled
*before* any image is decoded, and only the frames those transitions touch are decoded. Frames are stored
once; transitions index into them (docs/interfaces.md).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.meta import read_reboot_meta
from reboot_lerobot.data.reader import data_files, read_columns, read_frames, resolve_root, transitions
from reboot_lerobot.hand.constants import CONTROL_HZ
from reboot_lerobot.hand.features import CAMERAS, IN_HAND_ACTION_DIM, STATE_DIM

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
    # drawn uniformly from this source alone (None: all, or the pooled draw)
    num_transitions: int | None = None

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
    # the action's names (absolute joint targets or offsets, `schemas.RELATIVE_JOINT_KEYS`); None: not checked
    action_names: tuple[str, ...] | None = None

    @classmethod
    def from_features(cls, features: dict, fps: int) -> PriorSpec:
        cams = S.camera_names(features)
        sizes = {tuple(features[S.image_key(c)]["shape"][:2]) for c in cams}
        if len(sizes) > 1:
            raise ValueError(f"cameras have different image sizes {sizes}; the buffers need one square size")
        (h, w), = sizes or {(0, 0)}
        return cls(cameras=cams, image_size=int(h), state_dim=int(features[S.STATE]["shape"][0]),
                   action_dim=int(features[S.ACTION]["shape"][0]), fps=int(fps),
                   include_env_state=S.ENV_STATE in features,
                   action_names=tuple(features[S.ACTION].get("names") or ()) or None)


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


def check_compatible(name: str, info: dict, spec: PriorSpec) -> None:
    """Raise one error listing every way the dataset ``info`` differs from ``spec``, with the fix."""
    feats = info["features"]
    problems = []
    cams = S.camera_names(feats)
    if set(cams) != set(spec.cameras):
        problems.append(
            f"cameras {sorted(cams)} != expected {sorted(spec.cameras)} (record the prior task with "
            "the same cameras, or set the current task's cameras to match)"
        )
    for cam in set(cams) & set(spec.cameras):
        h, w = feats[S.image_key(cam)]["shape"][:2]
        if (h, w) != (spec.image_size, spec.image_size):
            problems.append(f"camera {cam!r} is {h}x{w}, expected {spec.image_size}x{spec.image_size} (set "
                            f"image_size={h} for the current task, or re-record/resize the prior dataset)")
    for key, want, label in ((S.STATE, spec.state_dim, "state"), (S.ACTION, spec.action_dim, "action")):
        if key not in feats:
            problems.append(f"no {key!r} feature (a replay dataset needs one; write it with ReplayWriter)")
        elif feats[key]["shape"][0] != want:
            problems.append(
                f"{label} dim {feats[key]['shape'][0]} != expected {want} ({key}; in-hand replay uses "
                f"{IN_HAND_ACTION_DIM}-D actions and {STATE_DIM}-D state)"
            )
    names = tuple(feats.get(S.ACTION, {}).get("names") or ())
    if spec.action_names and names and names != spec.action_names:
        kind = {True: "joint offsets (relative control)", False: "absolute joint targets"}
        problems.append(
            f"actions are {kind[names[0].endswith('.delta')]} ({names[0]}, ...), the current task's "
            f"are {kind[spec.action_names[0].endswith('.delta')]} ({spec.action_names[0]}, ...) (set "
            "--learner.joint_step_rad as the prior was recorded, or record the prior again)"
        )
    if info["fps"] != spec.fps:
        problems.append(
            f"fps {info['fps']} != expected {spec.fps} (prior data must come from the same control "
            "rate; re-record at the current fps)"
        )
    if spec.include_env_state and S.ENV_STATE not in feats:
        problems.append(f"no {S.ENV_STATE!r} (the current task asks for the object state; set "
                        "include_env_state=False or use sim data recorded with it)")
    if S.REWARD not in feats:
        problems.append(
            f"no {S.REWARD!r} column (not a replay dataset; goal images and reset demos are not prior data)"
        )
    if problems:
        raise ValueError(f"prior dataset {name!r} is incompatible with the current task:\n  - "
                         + "\n  - ".join(problems))


@dataclass
class _Loaded:
    table: pa.Table
    starts: np.ndarray
    info: dict
    root: Path


_ARROW = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(), "int32": pa.int32(),
          "bool": pa.bool_()}


def check_data_matches_info(name: str, root: Path, info: dict) -> None:
    """Every data file's columns have the dtype and size `meta/info.json` declares; the error names the
    dataset, the feature and the file (a dataset whose files were replaced or edited by hand)."""
    problems = []
    for f in data_files(root):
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
            raise ValueError(
                f"prior dataset {name!r}: {what} is NaN or inf in {int(bad.sum())} of {len(bad)} rows "
                f"(first at row {int(np.flatnonzero(bad)[0])} of those loaded); non-finite data would "
                "turn every weight NaN. Fix or drop those episodes, or leave this dataset out"
            )


def _open_source(src: PriorSource, spec: PriorSpec) -> _Loaded:
    from lerobot.datasets.io_utils import load_info

    root = resolve_root(src)
    info = load_info(root).to_dict()
    check_compatible(src.name, info, spec)
    check_data_matches_info(src.name, root, info)
    cols = ["index", "episode_index", "frame_index", S.ACTION, S.REWARD, S.DONE, S.TRUNCATED, S.IS_FINAL_OBS,
            S.REWARD_SOURCE]
    table = read_columns(root, cols)
    starts, _ = transitions(table)
    if not src.relabel:
        meta = read_reboot_meta(root)
        if S.REWARD_SOURCE in table.column_names:
            codes = table.column(S.REWARD_SOURCE).to_numpy()[starts]
            ok = np.isin(codes, [int(S.RewardSource.VICE_FROZEN), int(S.RewardSource.ENV)])
        else:
            ok = np.full(len(starts), "reward_provenance" in meta)
        if not ok.all():
            raise ValueError(
                f"prior dataset {src.name!r} has relabel=False (another object: keep its rewards) but "
                f"{int((~ok).sum())} of its {len(ok)} transitions carry no frozen reward; run "
                "`reboot-freeze-rewards` on it with its own task's classifier, or set relabel=True "
                "if it is the same object"
            )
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
                raise ValueError(
                    f"prior source {s.name!r} asks for num_transitions={s.num_transitions} but holds "
                    f"only {len(x.starts)} transitions; lower it or drop it (None keeps all)"
                )
            x.starts = np.sort(rng.choice(x.starts, size=s.num_transitions, replace=False))
    total = sum(len(x.starts) for x in loaded)
    if num_transitions is None:
        pick = np.arange(total)
    elif num_transitions > total:
        raise ValueError(
            f"num_transitions={num_transitions} but the prior sources hold only {total} transitions "
            f"({', '.join(f'{s.name}: {len(x.starts)}' for s, x in zip(srcs, loaded))}); "
            "lower num_transitions or add sources"
        )
    else:
        pick = np.sort(rng.choice(total, size=num_transitions, replace=False))
    offsets = np.cumsum([0] + [len(x.starts) for x in loaded])
    workers = num_workers or max(1, min(8, os.cpu_count() or 1))

    obs_parts: dict[str, list[np.ndarray]] = {}
    parts: dict[str, list[np.ndarray]] = {
        k: [] for k in ("act", "rew", "term", "trunc", "oi", "ni", "rel", "src")
    }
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
            # A dataset without next.truncated cannot tell a time limit from a failure: its episode ends
            # bootstrap (a time limit) rather than count as drops, which the learner values below anything
            # else.
            log.warning(
                "prior %s has no %s column: its episode ends are treated as time limits, not failures",
                src.name,
                S.TRUNCATED,
            )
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


def _load_frames(x: _Loaded, frames: np.ndarray, spec: PriorSpec, workers: int) -> dict[str, np.ndarray]:
    keys = (
        [S.STATE] + ([S.ENV_STATE] if spec.include_env_state else []) + [S.image_key(c) for c in spec.cameras]
    )
    return read_frames(x.root, x.info, x.table, frames, keys, workers)
