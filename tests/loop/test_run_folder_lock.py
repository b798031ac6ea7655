"""One writer per run folder: a second `reboot-train` (or a freeze) on a live run is refused at once naming
the holder, and a trainer holds its folder for its whole life."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from test_reboot_loop import small_cfg

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.writer_lock import LOCK_NAME
from reboot_lerobot.errors import WriterBusyError

# Holds folders the way a live trainer does (its run folder and replay root), without its start-up cost.
HOLDER = textwrap.dedent("""
    import sys, time
    from reboot_lerobot.data.writer_lock import acquire
    locks = [acquire(p, "--output_dir") for p in sys.argv[1:]]
    print("HELD", flush=True)
    time.sleep(600)
""")


def _spawn(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", HOLDER, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ},
    )


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name != LOCK_NAME}


def test_second_train_on_a_live_run_folder_is_refused(tmp_path, monkeypatch, capsys):
    from reboot_lerobot.cli import train as train_cli
    from reboot_lerobot.data.freeze import freeze_rewards
    from reboot_lerobot.loop.autonomous import RebootTrainer, train

    out = tmp_path / "run"
    cfg = small_cfg("three_prong_pose_a", out, total_env_steps=15, episode_steps=15, eval_every=1000,
                    freeze_at_end=False)
    train(cfg)
    before = _digest(out)
    child = _spawn(str(out), str(out / "replay"))  # a live `reboot-train --resume=true`
    try:
        assert child.stdout.readline().startswith("HELD")
        with pytest.raises(WriterBusyError, match=rf"{out}.*pid {child.pid}.*--output_dir"):
            RebootTrainer(
                small_cfg("three_prong_pose_a", out, total_env_steps=30, episode_steps=15, resume=True)
            )
        with pytest.raises(WriterBusyError, match=str(out / "replay")):
            freeze_rewards(out / "replay", lambda b: [0.0] * len(b[S.STATE]), checkpoint_id="x")
        monkeypatch.setattr(sys, "argv", ["reboot-train", f"--output_dir={out}", "--resume=true",
                                          "--reward.type=ground_truth", "--reset.mode=oracle"])
        with pytest.raises(SystemExit) as exit_info:
            train_cli.main()
        err = capsys.readouterr().err.strip().splitlines()
        assert exit_info.value.code == 1 and len(err) == 1 and f"pid {child.pid}" in err[0]
        assert _digest(out) == before  # the live run's folder is untouched
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    # A trainer holds its run folder for its life: another process is refused until it is done.
    trainer = RebootTrainer(small_cfg("three_prong_pose_a", out, total_env_steps=30, episode_steps=15,
                                      eval_every=1000, freeze_at_end=False, resume=True))
    probe = _spawn(str(out))
    assert probe.wait(timeout=60) == 1 and "is being written by another process" in probe.stderr.read()
    trainer.run()
    assert not (out / LOCK_NAME).exists()
    assert json.loads((out / "replay" / "meta" / "info.json").read_text())["total_episodes"] == 2
