"""One writer per dataset root and per run folder: a second writer is refused at once naming the live holder,
a lock left by a SIGKILLed writer is no obstacle, and stock LeRobot loads a root that holds the lock file."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.writer_lock import LOCK_NAME, acquire
from reboot_lerobot.errors import WriterBusyError

# A live recording: two complete episodes on disk, then it waits in the middle of the third (the writer open).
WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    import reboot_lerobot
    from reboot_lerobot.data.writer import EpisodeWriter
    from tests_helpers_frames import FEATURES, frame
    w = EpisodeWriter(sys.argv[1], "local/lock", FEATURES, reboot_meta={"kind": "lock_test"}, background=False)
    for ep in range(2):
        for t in range(4):
            w.add_frame(frame(ep, t))
        w.save_episode()
    w.add_frame(frame(2, 0))
    print("HELD", flush=True)
    time.sleep(600)
""")  # noqa: E501

# Two writers told to create the same new root at the same moment.
CREATOR = textwrap.dedent("""
    import os, sys, time
    import reboot_lerobot
    from reboot_lerobot.data.writer import EpisodeWriter
    from reboot_lerobot.errors import WriterBusyError
    from tests_helpers_frames import FEATURES
    root, go = sys.argv[1], sys.argv[2]
    print("READY", flush=True)
    while not os.path.exists(go):
        time.sleep(0.001)
    try:
        w = EpisodeWriter(root, "local/lock", FEATURES, reboot_meta={"kind": "lock_test"}, background=False)
    except WriterBusyError as e:
        print("BUSY", e, flush=True)
        sys.exit(0)
    print("OK", flush=True)
    time.sleep(8)
    w.close()
""")

HELPERS = textwrap.dedent("""
    import numpy as np
    from reboot_lerobot.data import schemas as S
    FEATURES = {S.STATE: {"dtype": "float32", "shape": (19,), "names": None},
                S.ACTION: {"dtype": "float32", "shape": (19,), "names": None}}
    def frame(ep, t):
        return {S.STATE: np.full(19, ep, np.float32), S.ACTION: np.full(19, t, np.float32), "task": "t_pipe"}
""")


def _spawn(tmp_path: Path, script: str, *args: str) -> subprocess.Popen:
    (tmp_path / "tests_helpers_frames.py").write_text(HELPERS)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen(
        [sys.executable, "-c", script, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _wait_for(proc: subprocess.Popen, word: str, timeout: float = 180) -> str:
    deadline = time.time() + timeout
    while time.time() < deadline:
        line = proc.stdout.readline()
        if line.startswith(word):
            return line
        if not line and proc.poll() is not None:
            pytest.fail(f"child ended ({proc.returncode}) before {word}: {proc.stderr.read()[-2000:]}")
    pytest.fail(f"no {word} within {timeout} s")


def _outcome(proc: subprocess.Popen, timeout: float = 120) -> str:
    deadline = time.time() + timeout
    while time.time() < deadline:
        line = proc.stdout.readline()
        if line.startswith(("BUSY", "OK")):
            return line.split()[0]
        if not line and proc.poll() is not None:
            return f"ended {proc.returncode}: {proc.stderr.read()[-2000:]}"
    return "timeout"


def _kill(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name != LOCK_NAME}


def _features():
    return {S.STATE: {"dtype": "float32", "shape": (19,), "names": None},
            S.ACTION: {"dtype": "float32", "shape": (19,), "names": None}}


def test_second_writer_on_a_live_dataset_root_is_refused_and_lerobot_still_loads(
    tmp_path, monkeypatch, capsys
):
    from lerobot.datasets import LeRobotDataset

    from reboot_lerobot.cli import record
    from reboot_lerobot.data.writer import EpisodeWriter

    root = tmp_path / "demos"
    child = _spawn(tmp_path, WRITER, str(root))
    try:
        _wait_for(child, "HELD")
        before = _digest(root)
        holder = (root / LOCK_NAME).read_text()
        assert holder.startswith(f"pid {child.pid}:")
        t0 = time.perf_counter()
        with pytest.raises(WriterBusyError, match=rf"{root}.*pid {child.pid}.*kill {child.pid}"):
            EpisodeWriter(root, "local/lock", _features(), reboot_meta={"kind": "lock_test"})
        assert time.perf_counter() - t0 < 2.0  # refused at once, nothing waited for
        # The same through the command: one line naming the root, the holder and the fix; no robot connects.
        monkeypatch.setattr(sys, "argv", ["reboot-record", f"--dataset.root={root}", "--num_episodes=1"])
        with pytest.raises(SystemExit) as exit_info:
            record.main()
        err = capsys.readouterr().err.strip().splitlines()
        assert exit_info.value.code == 1 and len(err) == 1
        assert str(root) in err[0] and f"pid {child.pid}" in err[0] and "--dataset.root" in err[0]
        assert _digest(root) == before  # nothing of the live dataset was touched
        # Stock LeRobot reads the live root, lock file and all, as the two episodes sealed so far.
        ds = LeRobotDataset("local/lock", root=root, video_backend="pyav")
        assert ds.meta.total_episodes == 2 and len(ds) == 8 and int(ds[7]["episode_index"]) == 1
    finally:
        _kill(child)


def test_a_lock_left_by_a_sigkilled_writer_is_no_obstacle(tmp_path):
    from lerobot.datasets import LeRobotDataset

    from reboot_lerobot.data.writer import EpisodeWriter

    root = tmp_path / "demos"
    child = _spawn(tmp_path, WRITER, str(root))
    try:
        _wait_for(child, "HELD")
    finally:
        _kill(child)
    assert (root / LOCK_NAME).read_text().startswith(f"pid {child.pid}:")  # the stale file is still there
    import numpy as np

    w = EpisodeWriter(root, "local/lock", _features(), reboot_meta={"kind": "lock_test"}, background=False)
    assert (root / LOCK_NAME).read_text().startswith(f"pid {os.getpid()}:")
    for t in range(4):
        w.add_frame(
            {S.STATE: np.full(19, 2, np.float32), S.ACTION: np.full(19, t, np.float32), "task": "t_pipe"}
        )
    w.save_episode()
    w.close()
    assert not (root / LOCK_NAME).exists()  # given back on close
    ds = LeRobotDataset("local/lock", root=root, video_backend="pyav")
    assert ds.meta.total_episodes == 3 and float(ds[11]["observation.state"][0]) == 2.0


def test_two_writers_creating_one_new_root_at_once_one_is_refused(tmp_path):
    root, go = tmp_path / "new", tmp_path / "go"
    children = [_spawn(tmp_path, CREATOR, str(root), str(go)) for _ in range(2)]
    try:
        for c in children:
            _wait_for(c, "READY")
        go.touch()
        outcomes = sorted(_outcome(c) for c in children)
        for c in children:
            c.wait(timeout=120)
    finally:
        for c in children:
            _kill(c)
    assert outcomes == ["BUSY", "OK"]  # never two writers, never a FileExistsError from LeRobot's create
    assert json.loads((root / "meta" / "info.json").read_text())["total_episodes"] == 0
    # no lock file left aside
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded")
def test_the_lock_is_reentrant_within_a_process_and_not_inherited_by_a_fork(tmp_path):
    folder = tmp_path / "f"
    outer = acquire(folder)
    inner = acquire(folder)  # the trainer holds the run folder; the end-of-run freeze takes it again
    inner.release()
    assert (folder / LOCK_NAME).exists()
    pid = os.fork()
    if pid == 0:  # the child's copy of the descriptor is closed: the lock is the parent's alone
        try:
            acquire(folder)
            os._exit(3)
        except WriterBusyError:
            os._exit(0)
    assert os.waitpid(pid, 0)[1] == 0
    outer.release()
    assert not folder.exists()  # created by the lock, nothing written: removed again
