"""A damaged file is named with its cause and the fix (never a bare JSONDecodeError / ArrowInvalid /
SafetensorError), and a damaged newest checkpoint gives way to the intact one before it."""

from __future__ import annotations

import dataclasses
import json
import logging
import shutil
import sys
from pathlib import Path

import pytest
from test_reboot_loop import small_cfg

from reboot_lerobot.errors import DamagedFileError
from reboot_lerobot.loop.autonomous import train
from reboot_lerobot.loop.checkpoint import complete_checkpoints, last_checkpoint

ARGS = [
    "--task=three_prong_pose_a",
    "--robot.type=reboot_hand_sim",
    "--robot.image_size=32",
    "--reward.type=ground_truth",
    "--reset.mode=oracle",
    "--learner.use_images=false",
    "--learner.use_object_state=true",
    "--policy.batch_size=16",
    "--total_env_steps=45",
    "--episode_steps=15",
    "--start_steps=30",
    "--eval_every=1000",
    "--tensorboard=false",
    "--freeze_at_end=false",
    "--resume=true",
]


def _cfg(out: Path, **kw):
    return small_cfg(
        "three_prong_pose_a",
        out,
        **{"total_env_steps": 30, "episode_steps": 15, "eval_every": 1000, "freeze_at_end": False, **kw},
    )


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    """Two episodes; checkpoints at 15 and 30 steps and the end-of-run re-save (the newest two kept)."""
    out = tmp_path_factory.mktemp("damaged") / "run"
    train(_cfg(out))
    return out


@pytest.fixture
def run(finished_run: Path, tmp_path: Path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(finished_run, out, symlinks=True)
    return out


def _cut(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def _garble(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[: min(16, len(data))] = b"\xff\xfe{not json}\xff\xff\xff\xff"[: min(16, len(data))]
    path.write_bytes(bytes(data))


def _garble_task_name(path: Path) -> None:
    """A flipped byte inside the stored task string: the parquet file still opens, the name no longer
    decodes."""
    data = bytearray(path.read_bytes())
    data[data.index(b"three_prong_pose_a") + 5] ^= 0xFF
    path.write_bytes(bytes(data))


DATASET_DAMAGE = {
    "replay/meta/reboot.json": lambda p: p.write_text('{"kind": "replay", "task": "three_pr'),
    "replay/meta/tasks.parquet": _garble_task_name,
}


@pytest.mark.parametrize("name", list(DATASET_DAMAGE))
def test_a_damaged_dataset_metadata_file_is_named(run: Path, name: str, monkeypatch, capsys) -> None:
    DATASET_DAMAGE[name](run / name)
    with pytest.raises(DamagedFileError, match=rf"{run / name} is damaged \(.+\); (restore|delete)"):
        train(_cfg(run, total_env_steps=45, resume=True))
    # The command says it in one line, naming the file, the cause and the fix.
    from reboot_lerobot.cli import train as train_cli

    monkeypatch.setattr(sys, "argv", ["reboot-train", f"--output_dir={run}", *ARGS])
    with pytest.raises(SystemExit) as exit_info:
        train_cli.main()
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_info.value.code == 1 and len(err) == 1 and str(run / name) in err[0]
    assert "restore it" in err[0] or "delete it" in err[0]


def test_a_cut_tasks_file_is_still_rebuilt_from_the_episodes(run: Path) -> None:
    """What repair can rebuild is rebuilt, not refused: a tasks file cut short by a kill."""
    _cut(run / "replay/meta/tasks.parquet")
    assert train(_cfg(run, total_env_steps=45, resume=True)) == []
    assert json.loads((run / "replay/meta/info.json").read_text())["total_episodes"] == 3


CHECKPOINT_DAMAGE = {
    "training_state.pt": _cut,
    "policy/model.safetensors": _cut,
    "policy/config.json": _garble,
}


@pytest.mark.parametrize("name", list(CHECKPOINT_DAMAGE))
def test_a_damaged_newest_checkpoint_falls_back_to_the_older_one(run: Path, name: str, caplog) -> None:
    newest, older = last_checkpoint(run), complete_checkpoints(run)[-2]
    CHECKPOINT_DAMAGE[name](newest / name)
    with caplog.at_level(logging.WARNING):
        rows = train(_cfg(run, total_env_steps=45, resume=True))
    assert f"{newest / name} is damaged" in caplog.text
    assert f"resuming from the older checkpoint {older}" in caplog.text
    assert rows == [] and last_checkpoint(run) not in (newest, older)  # resumed, ran, checkpointed again


@pytest.mark.parametrize("name", list(CHECKPOINT_DAMAGE))
def test_the_only_checkpoint_damaged_is_named_with_the_fix(run: Path, name: str) -> None:
    newest = last_checkpoint(run)
    for p in complete_checkpoints(run):
        if p != newest:
            shutil.rmtree(p)
    CHECKPOINT_DAMAGE[name](newest / name)
    with pytest.raises(
        DamagedFileError, match=rf"every checkpoint in it: {newest / name}: .+\); move .* aside"
    ):
        train(dataclasses.replace(_cfg(run, total_env_steps=45), resume=True))


def test_a_damaged_prior_dataset_is_named(run: Path) -> None:
    from reboot_lerobot.data.prior import PriorSource, load_prior
    from reboot_lerobot.data.schemas import replay_features

    info = run / "replay/meta/info.json"
    _cut(info)
    with pytest.raises(DamagedFileError, match=rf"{info} is damaged \(invalid JSON .*\); restore it"):
        load_prior(
            [PriorSource(root=str(run / "replay"))], expected=replay_features(32, include_env_state=True)
        )


def test_a_cut_vice_checkpoint_is_named_by_the_command(
    run: Path, tmp_path: Path, monkeypatch, capsys
) -> None:
    from lerobot_policy_vice import ViceConfig, ViceRewardModel

    from reboot_lerobot.cli import freeze_rewards as freeze_cli
    from reboot_lerobot.hand.features import CAMERAS

    ckpt = tmp_path / "vice"
    ViceRewardModel(ViceConfig(cameras=list(CAMERAS), image_size=32, width_mult=0.25, hidden_dim=16,
                               device="cpu")).save_pretrained(ckpt)
    _cut(ckpt / "model.safetensors", keep=0.9)
    monkeypatch.setattr(
        sys, "argv", ["reboot-freeze-rewards", f"--root={run / 'replay'}", f"--checkpoint={ckpt}"]
    )
    with pytest.raises(SystemExit) as exit_info:
        freeze_cli.main()
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_info.value.code == 1 and len(err) == 1
    assert f"{ckpt / 'model.safetensors'} is damaged (cut short" in err[0] and "retrain it" in err[0]


def _flip(path: Path) -> None:
    """One byte of the weights changed: the file still parses and loads (finite values), so only its checksum
    can tell."""
    raw = bytearray(path.read_bytes())
    raw[-len(raw) // 4] ^= 0x01
    path.write_bytes(bytes(raw))


def test_flipped_bytes_in_the_newest_checkpoints_weights_fall_back_to_the_older_one(
    run: Path, caplog
) -> None:
    newest, older = last_checkpoint(run), complete_checkpoints(run)[-2]
    _flip(newest / "policy/model.safetensors")
    with caplog.at_level(logging.WARNING):
        rows = train(_cfg(run, total_env_steps=45, resume=True))
    assert (
        f"{newest / 'policy/model.safetensors'} is damaged (its bytes differ from the sha256" in caplog.text
    )
    assert f"resuming from the older checkpoint {older}" in caplog.text
    assert rows == [] and last_checkpoint(run) not in (newest, older)
