"""Episode writers that keep a 10 Hz control loop free and lose at most the episode in progress.

``EpisodeWriter`` owns one LeRobot v3.0 dataset. The control loop only copies the frame into a queue
(``add_frame`` costs well under a millisecond, see ``scripts/bench_data.py``); a background thread does
LeRobot's ``add_frame`` (PNG staging), ``save_episode`` (parquet, stats, video encoding) and then seals the
episode: it closes every parquet file so its footer is on disk, and points the next episode at new
data/metadata/video files (what ``finalize()`` + ``LeRobotDataset.resume()`` do, minus resume's metadata
reload). A SIGKILL can then only hit files of the episode in progress, and ``repair_dataset`` removes those on
reopen. Reopening never deletes anything else: other damage stops with ``DamagedDatasetError`` unless
``quarantine_damaged=True``, and a dataset recorded for another task or object is refused
(``check_identity``). A writer holds the root's ``writer_lock`` from opening to ``close()``, so a second
writer on the same root is refused at once; a full disk stops it with ``NoSpaceError`` naming the root, every
sealed episode intact.

``ReplayWriter`` adds the replay row layout of docs/interfaces.md on top (one extra final-observation row per
episode, so next observations are never stored twice).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from reboot_lerobot.data import checksums
from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.meta import check_identity, read_reboot_meta, update_reboot_meta, write_reboot_meta
from reboot_lerobot.data.readable import check_dataset_meta, check_task_names
from reboot_lerobot.data.repair import RepairReport, repair_dataset
from reboot_lerobot.data.writer_lock import LOCK_NAME, acquire, only_the_lock
from reboot_lerobot.errors import NoSpaceError, disk_full, no_space_in
from reboot_lerobot.failpoints import kill_point
from reboot_lerobot.progress import quiet_library_bars

log = logging.getLogger(__name__)

_FRAME, _SAVE, _CLEAR, _STOP = "frame", "save", "clear", "stop"
_MIN_FREE = 1 << 20  # below this much free space a failed write is taken for a full disk


def _jsonable_features(features: dict) -> dict:
    return {k: {**ft, "shape": list(ft["shape"])} for k, ft in features.items()}


def _strip_default_features(features: dict) -> dict:
    from lerobot.utils.constants import DEFAULT_FEATURES

    return {k: v for k, v in features.items() if k not in DEFAULT_FEATURES}


def _same_schema(a: dict, b: dict) -> list[str]:
    """Differences between two feature dicts, as readable lines (empty when compatible)."""
    diffs = []
    for key in sorted(set(a) | set(b)):
        if key not in a or key not in b:
            diffs.append(f"{key}: {'missing on disk' if key not in a else 'not in the requested schema'}")
            continue
        fa, fb = a[key], b[key]
        for attr in ("dtype", "shape"):
            if tuple(np.atleast_1d(fa[attr])) != tuple(np.atleast_1d(fb[attr])):
                diffs.append(f"{key}.{attr}: on disk {fa[attr]}, requested {fb[attr]}")
    return diffs


def _seal_episode(ds) -> bool:
    """Close the parquet files of the episode just saved and point the next episode at fresh files.

    This is what ``finalize()`` + ``LeRobotDataset.resume()`` achieve, without resume's reload of every
    episode's metadata through ``datasets`` (half the write time, measured in scripts/bench_data.py). It uses
    LeRobot 0.6.1 internals (pinned); if they are not there it returns False and the caller does the slow
    path.
    """
    writer, meta = getattr(ds, "writer", None), getattr(ds, "meta", None)
    last = getattr(meta, "latest_episode", None)
    if (
        writer is None
        or last is None
        or not hasattr(meta, "_close_writer")
        or not hasattr(writer, "close_writer")
    ):
        return False
    writer.close_writer()  # data/chunk-*/file-*.parquet footer
    meta._close_writer()  # flushes the episode metadata buffer, meta/episodes/... footer
    # With no "latest" episode, LeRobot resumes after meta.episodes[-1] in the next data/video/metadata file.
    writer._latest_episode = None
    meta.latest_episode = None
    meta.episodes = [{k: (v[0] if isinstance(v, list) else v) for k, v in last.items()}]
    return True


# What a dataset without any episode may hold; anything else under its root is data and is never deleted.
_EMPTY_DATASET_FILES = {
    "meta/info.json",
    "meta/stats.json",
    "meta/tasks.parquet",
    "meta/reboot.json",
    "README.md",
    "meta/reboot_checksums.json",
}


def clear_empty_dataset(root: Path) -> None:
    """Empty a dataset root that holds no episode, so LeRobot can create it again (it needs a new folder).

    Only the metadata files of an empty dataset and empty folders are removed, one by one; a root holding any
    other file is refused, so a root with data is never deleted. The writer lock stays (and with it the root).
    """
    files = sorted(
        str(p.relative_to(root)) for p in root.rglob("*") if not p.is_dir() and p.name != LOCK_NAME
    )
    others = [f for f in files if f not in _EMPTY_DATASET_FILES]
    if others:
        raise RuntimeError(
            f"{root} holds no complete episode but still holds {others[:10]}; refusing to recreate "
            "it. Move those files away (or repair with quarantine_damaged=True) and retry"
        )
    for f in files:
        (root / f).unlink()
    for d in sorted((p for p in root.rglob("*") if p.is_dir()), key=lambda p: len(p.parts), reverse=True):
        d.rmdir()  # fails on a non-empty folder: nothing but empty folders goes
    if not (root / LOCK_NAME).exists():
        root.rmdir()


class EpisodeWriter:
    """Append episodes to the LeRobot dataset at ``root`` (created, or resumed and repaired if it exists).

    ``reboot_meta`` (kind, object, task, goal pose, ...) goes to ``meta/reboot.json``; ``card=True`` renders
    ``README.md`` from ``datasets_cards/<kind>.md.j2`` at ``close()``.
    """

    def __init__(self, root: str | Path, repo_id: str, features: dict, fps: int = 10,
                 robot_type: str | None = "reboot_hand", reboot_meta: Mapping[str, Any] | None = None,
                 background: bool = True, card: bool = True, image_writer_threads: int = 0,
                 max_queue: int = 0, on_episode_saved: Callable[[int], None] | None = None,
                 quarantine_damaged: bool = False):
        from lerobot.datasets import LeRobotDataset  # heavy import, kept out of module import time

        quiet_library_bars()  # piped or logged, no "Map" bar per saved episode

        self._LeRobotDataset = LeRobotDataset
        self.root = Path(root)
        self.repo_id = repo_id
        self.features = dict(features)
        self.fps = int(fps)
        self.use_videos = any(ft["dtype"] == "video" for ft in features.values())
        self.card = card
        self.on_episode_saved = on_episode_saved  # called from the writer thread once an episode is durable
        self._image_writer_threads = image_writer_threads
        self.repair_report: RepairReport | None = None
        self.put_seconds: list[float] = []  # caller-side cost of add_frame, for the benchmark
        self._error: BaseException | None = None
        self._pending_frames = 0
        self._quarantine_damaged = quarantine_damaged
        self._ds = None
        self._lock = acquire(self.root, flag="dataset root")  # before anything is read: one writer per root
        try:
            if (self.root / "meta").is_dir():  # before repair touches anything: the same task, or refuse
                check_identity(self.root, reboot_meta or {})
                check_task_names(self.root)
            self._ds = self._open(robot_type)
            meta = {"schema": {"features": _jsonable_features(self.features), "fps": self.fps,
                               "use_videos": self.use_videos, "robot_type": robot_type}, "repo_id": repo_id}
            meta.update(reboot_meta or {})
            update_reboot_meta(self.root, **meta)
        except BaseException as exc:
            self._lock.release()
            if self._out_of_space(exc):
                raise NoSpaceError(self.root, "opening the dataset") from exc
            raise
        self._queue: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        if background:
            self._queue = queue.Queue(maxsize=max_queue)
            self._thread = threading.Thread(target=self._run, name=f"EpisodeWriter[{repo_id}]", daemon=True)
            self._thread.start()

    # ---------------------------------------------------------------- opening / reopening
    def _kwargs(self) -> dict:
        kw: dict[str, Any] = {"video_backend": "pyav", "image_writer_threads": self._image_writer_threads}
        if self.use_videos:
            from lerobot.configs.video import RGBEncoderConfig

            kw["rgb_encoder"] = RGBEncoderConfig(vcodec="libsvtav1")  # never "auto": it picks NVENC on CPU
        return kw

    def _open(self, robot_type: str | None):
        if (self.root / "meta").is_dir():
            self.repair_report = repair_dataset(self.root, quarantine_damaged=self._quarantine_damaged)
            # what repair cannot rebuild (a garbled task name) is named, not bare
            check_dataset_meta(self.root)
            if self.repair_report.kept_episodes == 0:  # no episode yet: start over, keep our metadata
                keep = {k: v for k, v in read_reboot_meta(self.root).items() if k != "format_version"}
                clear_empty_dataset(self.root)
                ds = self._create(robot_type)
                if keep:
                    write_reboot_meta(self.root, keep)
                return ds
            from lerobot.datasets import LeRobotDatasetMetadata

            on_disk = _strip_default_features(LeRobotDatasetMetadata(self.repo_id, root=self.root).features)
            diffs = _same_schema(on_disk, self.features)
            if diffs:
                raise ValueError(f"{self.root} already holds a dataset with other features ("
                                 + "; ".join(diffs) + "); write to a new root or use the same schema")
            return self._LeRobotDataset.resume(self.repo_id, root=self.root, **self._kwargs())
        if not only_the_lock(self.root):
            raise FileExistsError(
                f"{self.root} exists and is not a LeRobot dataset; choose an empty or new root"
            )
        return self._create(robot_type)

    def _create(self, robot_type: str | None):
        with self._lock.set_aside():  # LeRobot creates the root itself; the lock waits beside it meanwhile
            return self._LeRobotDataset.create(
                self.repo_id,
                fps=self.fps,
                features=self.features,
                root=self.root,
                robot_type=robot_type,
                use_videos=self.use_videos,
                **self._kwargs(),
            )

    # ---------------------------------------------------------------- caller side (control loop)
    def add_frame(self, frame: Mapping[str, Any]) -> None:
        """Queue one frame (feature key -> value, plus ``"task"``); never waits for disk."""
        t0 = time.perf_counter()
        self._raise_if_failed()
        item = {k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v) for k, v in frame.items()}
        if "task" not in item:
            raise KeyError("frame has no 'task' string; LeRobot stores it per frame (e.g. the object name)")
        self._pending_frames += 1
        self._submit((_FRAME, item))
        self.put_seconds.append(time.perf_counter() - t0)

    def save_episode(self) -> None:
        """End the episode: it is flushed to disk (and finalized) in the background."""
        self._raise_if_failed()
        if self._pending_frames == 0:
            raise RuntimeError("save_episode() with no frames since the last save; add frames first")
        self._pending_frames = 0
        self._submit((_SAVE, None))

    def discard_episode(self) -> None:
        """Drop the frames of the episode in progress (e.g. a failed reset)."""
        self._pending_frames = 0
        self._submit((_CLEAR, None))

    def flush(self) -> None:
        """Block until every queued frame and episode is on disk (not for the control loop)."""
        if self._queue is not None:
            self._queue.join()
        self._raise_if_failed()

    def close(self) -> None:
        """Flush, drop an unsaved partial episode, finalize, write the card, and give the root's lock back.

        After a failure nothing more is written (finalising half-written files only adds a second, misleading
        error): every sealed episode is already complete on disk, the open one is dropped on the next open."""
        try:
            if self._thread is not None and self._thread.is_alive():
                self._queue.put((_STOP, None))
                self._thread.join()
            if self._ds is not None and self._error is None:
                if self._ds.has_pending_frames():
                    log.warning("closing %s with an unsaved partial episode; it is discarded", self.root)
                    self._ds.clear_episode_buffer()
                kill_point("writer.finalizing")
                try:
                    self._ds.finalize()
                except BaseException as exc:
                    self._error = exc
            self._ds = None
            self._raise_if_failed()
            if self.card and read_reboot_meta(self.root).get("kind") in S.KINDS:
                from reboot_lerobot.data.cards import write_card

                try:
                    write_card(self.root, repo_id=self.repo_id)
                except OSError as exc:
                    self._error = exc
                    self._raise_if_failed()
        finally:
            self._lock.release()

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    @property
    def num_episodes(self) -> int:
        """Episodes already on disk (the background thread may still be writing later ones)."""
        from lerobot.datasets.io_utils import load_info

        return load_info(self.root).total_episodes

    # ---------------------------------------------------------------- worker side
    def _submit(self, item: tuple[str, Any]) -> None:
        if self._queue is None:
            if self._error is not None and item[0] == _CLEAR:
                return  # nothing left to discard: the failure already ended the episode
            self._raise_if_failed()
            try:
                self._handle(*item)
            except BaseException as exc:
                self._error = exc
                self._raise_if_failed()
        else:
            self._queue.put(item)

    def _raise_if_failed(self) -> None:
        if self._error is None:
            return
        if self._out_of_space(self._error):
            raise NoSpaceError(
                self.root,
                "saving an episode",
                need_bytes=self._bytes_per_episode(),
                kept="every episode saved before is intact (the one in progress is dropped when the "
                "dataset is reopened)",
            ) from self._error
        raise RuntimeError(f"the dataset writer for {self.root} failed: {self._error!r}") from self._error

    def _out_of_space(self, exc: BaseException) -> bool:
        """ENOSPC in the error's causes, or a disk with less room than an episode: LeRobot's image writer
        swallows the ENOSPC of a PNG cut short, and the error that surfaces is the PNG failing to read
        back."""
        return no_space_in(exc) or disk_full(self.root, self._bytes_per_episode() or _MIN_FREE)

    def _bytes_per_episode(self) -> int | None:
        """This dataset's mean bytes per sealed episode (what the next one needs, roughly)."""
        try:
            n = self.num_episodes
            size = sum(p.stat().st_size for p in self.root.rglob("*") if p.is_file())
        except (OSError, ValueError, KeyError):
            return None
        return size // n if n else None

    def _handle(self, op: str, payload: Any) -> None:
        if self._ds is None:
            self._ds = self._LeRobotDataset.resume(self.repo_id, root=self.root, **self._kwargs())
        if op == _FRAME:
            self._ds.add_frame(payload)
        elif op == _SAVE:
            episode_index = self._ds.meta.total_episodes
            self._ds.save_episode()
            kill_point("writer.saved")  # saved by LeRobot, not yet sealed: still the open episode
            # Close every parquet writer now: footers on disk = this episode survives a crash.
            if not _seal_episode(self._ds):
                self._ds.finalize()
                self._ds = None  # reopened with resume() on the next frame
            kill_point("writer.sealed")
            checksums.record_new(self.root)  # its files are sealed: their bytes are now checked on every open
            if self.on_episode_saved is not None:
                self.on_episode_saved(episode_index)
        elif op == _CLEAR:
            self._ds.clear_episode_buffer()

    def _run(self) -> None:
        while True:
            op, payload = self._queue.get()
            try:
                if op == _STOP:
                    return
                if self._error is None:
                    self._handle(op, payload)
            except BaseException as exc:  # surfaced to the caller on its next call
                # the caller's next call says so, with the path: no traceback here
                if self._out_of_space(exc):
                    log.error("dataset writer for %s: no space left on the device", self.root)
                else:
                    log.exception("dataset writer for %s failed", self.root)
                self._error = exc
            finally:
                self._queue.task_done()


class ReplayWriter:
    """Replay rows in the layout of docs/interfaces.md, over an ``EpisodeWriter``.

    Per step call ``add_step(obs_t, a_t, r_t, success_{t+1})``; at the end ``end_episode(o_T, terminated,
    truncated)`` marks the last transition done and appends the final-observation row.
    """

    def __init__(self, writer: EpisodeWriter, task: str):
        self.writer = writer
        self.task = task
        self._last: dict | None = None
        self._obs_keys = [k for k in writer.features if k.startswith("observation.")]

    def _obs(self, obs: Mapping[str, Any]) -> dict:
        missing = [k for k in self._obs_keys if k not in obs]
        if missing:
            raise KeyError(
                f"observation lacks {missing}; replay rows need every observation key of the schema "
                f"({self._obs_keys}); map gym observations with reboot_lerobot.learner.obs.gym_obs_to_batch"
            )
        out = {}
        for k in self._obs_keys:
            v = np.asarray(obs[k])
            if k.startswith(S.IMAGE_PREFIX) and v.ndim == 3 and v.shape[0] == 3 and v.shape[-1] != 3:
                v = np.ascontiguousarray(v.transpose(1, 2, 0))  # CHW batch convention -> HWC storage
            if not k.startswith(S.IMAGE_PREFIX):  # images stay uint8 (or float in [0, 1]) as given
                v = v.astype(self.writer.features[k]["dtype"], copy=False)
            out[k] = v
        return out

    def add_step(self, obs: Mapping[str, Any], action: np.ndarray, reward: float, success: bool = False,
                 reward_source: S.RewardSource = S.RewardSource.ENV) -> None:
        if self._last is not None:
            self.writer.add_frame(self._last)
        self._last = {**self._obs(obs), S.ACTION: np.asarray(action, dtype=np.float32).reshape(-1),
                      S.REWARD: np.array([reward], np.float32), S.DONE: np.array([False]),
                      S.TRUNCATED: np.array([False]), S.SUCCESS: np.array([bool(success)]),
                      S.REWARD_SOURCE: np.array([int(reward_source)], np.int64),
                      S.IS_FINAL_OBS: np.array([False]), "task": self.task}

    def end_episode(self, final_obs: Mapping[str, Any], terminated: bool, truncated: bool) -> None:
        if self._last is None:
            raise RuntimeError(
                "end_episode() before any add_step(); an episode needs at least one transition"
            )
        last = self._last
        last[S.DONE] = np.array([bool(terminated or truncated)])
        last[S.TRUNCATED] = np.array([bool(truncated and not terminated)])
        self.writer.add_frame(last)
        self.writer.add_frame({**self._obs(final_obs), S.ACTION: last[S.ACTION],
                               S.REWARD: np.array([0.0], np.float32), S.DONE: last[S.DONE].copy(),
                               S.TRUNCATED: last[S.TRUNCATED].copy(), S.SUCCESS: last[S.SUCCESS].copy(),
                               S.REWARD_SOURCE: np.array([int(S.RewardSource.NONE)], np.int64),
                               S.IS_FINAL_OBS: np.array([True]), "task": self.task})
        self._last = None
        self.writer.save_episode()

    def discard_episode(self) -> None:
        self._last = None
        self.writer.discard_episode()
