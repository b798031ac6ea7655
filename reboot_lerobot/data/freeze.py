"""Freeze a task's classifier rewards into its replay dataset, with provenance (REBOOT §buffer
initialisation).

Rows from another object keep the rewards of the classifier trained for *their* task, so those rewards are
computed once, here, and stored in ``next.reward`` (reward of row t = classifier(o_{t+1}), the next
observation; final-observation rows get 0). Data files are rewritten one by one atomically (temp + rename);
per-episode and dataset stats are recomputed for the changed columns; the provenance (checkpoint id, sha256 of
its content, time) goes to ``meta/reboot.json`` and the card. Re-freezing needs ``refreeze=True``.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.atomic import atomic_write_json, atomic_write_parquet
from reboot_lerobot.data.meta import read_reboot_meta, update_reboot_meta, write_reboot_meta
from reboot_lerobot.data.reader import data_files, read_columns, read_frames, transitions
from reboot_lerobot.failpoints import kill_point
from reboot_lerobot.progress import progress_bar

log = logging.getLogger(__name__)

RewardFn = Callable[[dict[str, np.ndarray]], np.ndarray]


def checkpoint_sha256(path: str | Path) -> str:
    """Content hash of a checkpoint file or folder (every file, sorted by relative path)."""
    path = Path(path)
    digest = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    if not files:
        raise FileNotFoundError(f"checkpoint {path} holds no files to hash")
    for f in files:
        digest.update(str(f.relative_to(path.parent if path.is_file() else path)).encode())
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def _episode_rows(table: pa.Table) -> dict[int, np.ndarray]:
    ep = table.column("episode_index").to_numpy()
    return {int(e): np.flatnonzero(ep == e) for e in np.unique(ep)}


def _update_episode_stats(root: Path, features: dict, rewards: np.ndarray, sources: np.ndarray,
                          episodes: dict[int, np.ndarray]) -> None:
    from lerobot.datasets.compute_stats import aggregate_stats, compute_episode_stats
    from lerobot.datasets.io_utils import serialize_dict

    from reboot_lerobot.data.repair import _episode_stats

    new: dict[int, dict] = {}
    for e, rows in episodes.items():
        new[e] = compute_episode_stats(
            {S.REWARD: rewards[rows], S.REWARD_SOURCE: sources[rows]},
            {S.REWARD: features[S.REWARD], S.REWARD_SOURCE: features[S.REWARD_SOURCE]},
        )
    all_stats = []
    for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        table = pq.read_table(path)
        ids = table.column("episode_index").to_numpy()
        for key in (S.REWARD, S.REWARD_SOURCE):
            for stat in new[int(ids[0])][key]:
                col = f"stats/{key}/{stat}"
                if col not in table.column_names:
                    continue
                values = [np.asarray(new[int(e)][key][stat]).reshape(-1).tolist() for e in ids]
                i = table.column_names.index(col)
                table = table.set_column(i, col, pa.array(values, type=table.schema.field(col).type))
        _atomic_write(table, path, root)
        all_stats += [_episode_stats(r) for r in table.to_pylist()]
    atomic_write_json(root / "meta/stats.json", serialize_dict(aggregate_stats(all_stats)))


def _atomic_write(table: pa.Table, path: Path, root: Path) -> None:
    """Rewrite a sealed file in place; its new checksum is accepted before the rename (the freeze settles the
    manifest once, at the end, so that a kill on either side of any rename leaves an accepted file)."""
    from reboot_lerobot.data import checksums

    atomic_write_parquet(path, table, before_replace=checksums.rewrite_hook(root), compression="snappy")


def freeze_rewards(dataset_root: str | Path, reward_fn: RewardFn, provenance: Mapping[str, Any] | None = None,
                   refreeze: bool = False, batch_size: int = 256, workers: int = 2, *,
                   checkpoint_id: str | None = None, content_hash: str | None = None) -> dict[str, Any]:
    """Write ``reward_fn``'s rewards into the replay dataset at ``dataset_root``; returns the provenance
    record.

    ``provenance`` (or the ``checkpoint_id`` / ``content_hash`` shorthands) names the classifier and the
    sha256 of its content. Holds the root's writer lock throughout: a freeze never runs beside a recording.
    """
    from reboot_lerobot.data.writer_lock import acquire

    root = Path(dataset_root)
    if not (root / "meta" / "info.json").exists():
        raise FileNotFoundError(
            f"{root} is not a LeRobot dataset (no meta/info.json); pass the replay dataset root"
        )
    with acquire(root, flag="--root"):
        return _freeze(
            root, reward_fn, provenance, refreeze, batch_size, workers, checkpoint_id, content_hash
        )


def _freeze(
    dataset_root: Path,
    reward_fn: RewardFn,
    provenance: Mapping[str, Any] | None,
    refreeze: bool,
    batch_size: int,
    workers: int,
    checkpoint_id: str | None,
    content_hash: str | None,
) -> dict[str, Any]:
    provenance = dict(provenance or {})
    if checkpoint_id is not None:
        provenance["checkpoint_id"] = checkpoint_id
    if content_hash is not None:
        provenance["sha256"] = content_hash
    from lerobot.datasets.io_utils import load_info

    root = Path(dataset_root)
    if not (root / "meta" / "info.json").exists():
        raise FileNotFoundError(
            f"{root} is not a LeRobot dataset (no meta/info.json); pass the replay dataset root"
        )
    if not provenance.get("checkpoint_id"):
        raise ValueError("provenance needs 'checkpoint_id' (the classifier's path or Hub id) so the frozen "
                         "rewards stay traceable")
    from reboot_lerobot.data import checksums
    from reboot_lerobot.data.repair import FLAG, DamagedDatasetError

    altered = checksums.mismatched(root)  # rewriting them would record the damage as the good bytes
    if altered:
        raise DamagedDatasetError(
            f"{root} holds damage; no reward was frozen: "
            + "; ".join(f"{p.relative_to(root)}: {why}" for p, why in altered.items())
            + f". Set it aside with {FLAG}, or restore the files from a backup, then freeze"
        )
    meta = read_reboot_meta(root)
    previous = meta.get("reward_provenance")
    if (previous or meta.get("reward_freeze_pending")) and not refreeze:
        prev = previous or meta["reward_freeze_pending"]
        raise RuntimeError(f"{root} already holds rewards frozen with {prev.get('checkpoint_id')!r} "
                           f"(sha256 {str(prev.get('sha256'))[:16]}…, {prev.get('frozen_at')}); re-freezing "
                           "replaces them: pass --refreeze=true (refreeze=True) to do it on purpose")
    info = load_info(root).to_dict()
    feats = info["features"]
    missing = [k for k in (S.REWARD, S.REWARD_SOURCE, S.IS_FINAL_OBS) if k not in feats]
    if missing:
        raise ValueError(
            f"{root} lacks {missing}; only replay datasets (schemas.replay_features) can be frozen"
        )
    obs_keys = [k for k in feats if k.startswith("observation.")]

    table = read_columns(root, ["index", "episode_index", "frame_index", S.IS_FINAL_OBS])
    starts, nexts = transitions(table)
    n = len(table)
    rewards = np.zeros(n, np.float32)
    chunk = max(batch_size, 4096)  # rows decoded per read; the classifier sees batch_size at a time
    with progress_bar(total=len(starts), desc=f"freezing rewards of {root.name}", unit="row") as bar:
        for c in range(0, len(starts), chunk):
            nxt_chunk = nexts[c:c + chunk]
            obs_chunk = read_frames(root, info, table, nxt_chunk, obs_keys, workers)  # next observations
            for i in range(0, len(nxt_chunk), batch_size):
                rows = starts[c + i:c + i + batch_size]
                obs = {k: v[i:i + batch_size] for k, v in obs_chunk.items()}
                r = np.asarray(reward_fn(obs), dtype=np.float32).reshape(-1)
                if r.shape[0] != len(rows) or not np.all(np.isfinite(r)):
                    raise ValueError(
                        f"reward_fn returned {r.shape} values (finite: {bool(np.all(np.isfinite(r)))})"
                        f" for a batch of {len(rows)} observations; it must return one finite "
                        "reward per row"
                    )
                rewards[rows] = r
                bar.update(len(rows))
    sources = np.full(n, int(S.RewardSource.NONE), np.int64)
    sources[starts] = int(S.RewardSource.VICE_FROZEN)

    record = {
        **dict(provenance),
        "frozen_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "num_rows": int(len(starts)),
        "reward_min": float(rewards[starts].min()) if len(starts) else 0.0,
        "reward_mean": float(rewards[starts].mean()) if len(starts) else 0.0,
        "reward_max": float(rewards[starts].max()) if len(starts) else 0.0,
        "previous": (
            [*previous.get("previous", []), {k: v for k, v in previous.items() if k != "previous"}]
            if previous
            else []
        ),
    }
    update_reboot_meta(root, reward_freeze_pending=record)  # a crash mid-way still demands --refreeze

    start = 0
    for path in data_files(root):
        t = pq.read_table(path)
        m = len(t)
        for key, values in (
            (S.REWARD, rewards[start : start + m]),
            (S.REWARD_SOURCE, sources[start : start + m]),
        ):
            i = t.column_names.index(key)
            t = t.set_column(i, key, pa.array(values, type=t.schema.field(key).type))
        _atomic_write(t, path, root)
        kill_point("freeze.file_rewritten")  # some files frozen, others not yet
        start += m
    _update_episode_stats(root, feats, rewards, sources, _episode_rows(table))
    checksums.settle(root, [*data_files(root), *(root / "meta" / "episodes").glob("*/*.parquet")])

    meta = read_reboot_meta(root)
    meta.pop("reward_freeze_pending", None)
    meta["reward_provenance"] = record
    meta.pop("format_version", None)
    write_reboot_meta(root, meta)
    if meta.get("kind") in S.KINDS:
        from reboot_lerobot.data.cards import write_card

        write_card(root)
    log.info("froze %d rewards of %s with %s", len(starts), root, record["checkpoint_id"])
    return record
