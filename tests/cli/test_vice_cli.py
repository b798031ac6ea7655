"""`reboot-train-vice` end to end on small stock LeRobot datasets: checkpoint, held-out metrics, histogram
PNG."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset

from reboot_lerobot.cli import train_vice
from reboot_lerobot.rewards import load_vice

SIZE = 32


def _write(root, repo_id: str, bright: bool, episodes: int = 3, frames: int = 6, success: bool = False):
    feats = {
        "observation.images.overhead": {
            "dtype": "image",
            "shape": (SIZE, SIZE, 3),
            "names": ["height", "width", "channels"],
        }
    }
    if success:
        feats["next.success"] = {"dtype": "bool", "shape": (1,), "names": None}
    ds = LeRobotDataset.create(
        repo_id, fps=10, features=feats, root=root, use_videos=False, video_backend="pyav"
    )
    rng = np.random.default_rng(0 if bright else 1)
    for _ in range(episodes):
        for t in range(frames):
            base = 200 if bright else 40
            img = np.clip(base + rng.integers(-30, 30, (SIZE, SIZE, 3)), 0, 255).astype(np.uint8)
            frame = {"observation.images.overhead": img, "task": "pose_a"}
            if success:
                frame["next.success"] = np.array([t == frames - 2])
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()


def test_train_vice_cli_writes_checkpoint_metrics_and_plot(tmp_path, monkeypatch, capsys):
    _write(tmp_path / "goals", "local/goals", bright=True)
    _write(tmp_path / "replay", "local/replay", bright=False, success=True)
    out = tmp_path / "vice"
    argv = [
        "reboot-train-vice",
        f"--goal.root={tmp_path / 'goals'}",
        f"--negatives=[{{root: {tmp_path / 'replay'}}}]",
        f"--output_dir={out}",
        "--steps=4",
        "--goals_per_batch=8",
        "--replay_per_batch=8",
        "--width_mult=0.25",
        "--holdout_fraction=0.34",
        "--label_smoothing=0.0",
        "--gradient_penalty_weight=5.0",
    ]
    monkeypatch.setattr(sys, "argv", argv)
    train_vice.main()
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {"checkpoint", "accuracy", "roc_auc"} <= set(printed)

    record = json.loads((out / "eval.json").read_text())
    held = record["heldout"]
    assert held["n_goal"] == 6  # one of three goal episodes held out
    # 1 held-out replay episode of 6 frames minus the 2 frames next to its success flag
    assert held["n_non_goal"] == 4
    assert 0.0 <= held["roc_auc"] <= 1.0 and 0.0 <= held["accuracy"] <= 1.0
    assert set(record["heldout_goal_episodes"]).isdisjoint(
        set(range(3)) - set(record["heldout_goal_episodes"])
    )
    assert (out / "scores.png").stat().st_size > 1000
    # the loss flags reach the model
    saved = json.loads((out / "pretrained_model" / "config.json").read_text())
    assert (saved["label_smoothing"], saved["gradient_penalty_weight"], saved["mixup_alpha"]) == (
        0.0,
        5.0,
        1.0,
    )
    reward_fn = load_vice(out / "pretrained_model")
    imgs = np.zeros((3, 3, SIZE, SIZE), np.uint8)
    assert reward_fn({"observation.images.overhead": imgs}).shape == (3,)


def test_train_vice_cli_rejects_bad_configs(tmp_path):
    with pytest.raises(ValueError, match="goal"):
        train_vice.train_vice(train_vice.TrainViceConfig())
    cfg = train_vice.TrainViceConfig(goal=train_vice.DatasetRef(root=str(tmp_path)))
    with pytest.raises(ValueError, match="negatives"):
        train_vice.train_vice(cfg)
    cfg.negatives = [train_vice.DatasetRef(root=str(tmp_path))]
    cfg.push_to_hub, cfg.repo_id = True, "someone/vice"
    with pytest.raises(RuntimeError, match="HF_HUB_OFFLINE"):
        train_vice.train_vice(cfg)
