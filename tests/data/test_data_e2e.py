"""Each dataset kind end to end on real sim frames (64 px, a few episodes): write, stock LeRobot loading,
goal collection through the robot interface, reward freezing with provenance, cards, offline push, and a few
`lerobot-train` steps on the reset demos."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.writer import EpisodeWriter, ReplayWriter
from reboot_lerobot.hand.features import ACTION_KEYS, CAMERAS, STATE_KEYS, state_vector

SIZE = 64


def _robot(obj: str, start: str):
    from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig
    from reboot_lerobot.sim.reboot_hand_sim import RebootHandSim

    robot = RebootHandSim(RebootHandSimConfig(object=obj, image_size=SIZE, seed=0, start=start))
    robot.connect()
    return robot


def _obs_frame(obs: dict) -> dict:
    return {S.STATE: state_vector(obs), **{S.image_key(c): obs[c] for c in CAMERAS}}


@pytest.fixture(scope="module")
def datasets(tmp_path_factory) -> dict[str, Path]:
    from reboot_lerobot.data.goals import GoalProcedure, collect_goals, goal_writer
    from reboot_lerobot.tasks import goal_angle_deg, is_success

    base = tmp_path_factory.mktemp("data_e2e")
    rng = np.random.default_rng(0)
    out = {"goals": base / "goals", "reset": base / "reset", "replay": base / "replay"}

    robot = _robot("three_prong", "palm")
    proc = GoalProcedure(num_frames=30)  # 25 + 5: the last round is cut at num_frames
    with goal_writer(out["goals"], "local/goals", "three_prong_pose_a", SIZE, True, "image", proc,
                     robot_type=robot.name, source="test") as w:
        assert collect_goals(robot, "three_prong_pose_a", w, proc, rng=rng) == 30

    # Replay: random in-hand finger actions from the palm start, ground-truth reward, 2 episodes.
    with EpisodeWriter(
        out["replay"],
        "local/replay",
        S.replay_features(SIZE),
        robot_type=robot.name,
        reboot_meta={"kind": "replay", "task": "three_prong_pose_a", "object": "three_prong"},
    ) as w:
        rw = ReplayWriter(w, "three_prong_pose_a")
        for _ in range(2):
            robot.reset("palm")
            obs = robot.get_observation()
            for _ in range(6):
                q = np.array([obs[k] for k in STATE_KEYS])
                q[:16] += rng.uniform(-0.1, 0.1, 16)
                robot.send_action(dict(zip(ACTION_KEYS, map(float, q))))
                nxt = robot.get_observation()
                quat = robot.simulator.object_pose()[1]
                rw.add_step(_obs_frame(obs), q[:16], -goal_angle_deg("three_prong_pose_a", quat) / 180.0,
                            success=is_success("three_prong_pose_a", quat))
                obs = nxt
            rw.end_episode(_obs_frame(obs), terminated=False, truncated=True)
    robot.disconnect()

    # Reset demos: table start, a crude scripted reach (what matters here is the format), 2 episodes.
    robot = _robot("t_pipe", "table")
    with EpisodeWriter(
        out["reset"],
        "local/reset",
        S.reset_demo_features(SIZE),
        robot_type=robot.name,
        reboot_meta={"kind": "reset_demos", "object": "t_pipe", "collection": "test script"},
    ) as w:
        for _ in range(2):
            robot.reset("table")
            target = robot.simulator.object_pose()[0] + np.array([0.0, 0.0, 0.08])
            for _ in range(8):
                obs = robot.get_observation()
                a = np.concatenate([np.full(16, 0.3), target]).astype(np.float32)
                w.add_frame({**_obs_frame(obs), S.ACTION: a, "task": "t_pipe"})
                robot.send_action(dict(zip(ACTION_KEYS, map(float, a))))
            w.save_episode()
    robot.disconnect()
    return out


def test_every_kind_loads_with_stock_lerobot(datasets):
    from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata

    expect = {"goals": (2, 30), "replay": (2, 14), "reset": (2, 16)}
    for name, root in datasets.items():
        meta = LeRobotDatasetMetadata(f"local/{name}", root=root)
        assert (meta.total_episodes, meta.total_frames) == expect[name]
        assert meta.camera_keys == [S.image_key(c) for c in CAMERAS]
        assert meta.features[S.STATE]["names"] == list(STATE_KEYS)
        assert meta.features[S.image_key("palm")]["names"] == ["height", "width", "channels"]
        item = LeRobotDataset(f"local/{name}", root=root, video_backend="pyav")[0]
        assert item[S.image_key("overhead")].shape == (3, SIZE, SIZE)
        assert float(item[S.image_key("overhead")].std()) > 0.01  # a real rendered frame, not a blank
    assert LeRobotDatasetMetadata("local/reset", root=datasets["reset"]).features[S.ACTION]["shape"] == (19,)
    assert LeRobotDatasetMetadata("local/replay", root=datasets["replay"]).features[S.ACTION]["shape"] == (
        16,
    )


def test_goal_set_follows_the_procedure(datasets):
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset("local/goals", root=datasets["goals"], video_backend="pyav")
    rounds = np.array([int(ds[i][S.GOAL_ROUND]) for i in range(len(ds))])
    assert (rounds[:25] == 0).all() and (rounds[25:] == 1).all()
    angles = np.array([float(ds[i][S.GOAL_ANGLE]) for i in range(len(ds))])
    assert np.median(angles) < 5.0  # placed by the simulator in the task's goal pose
    actions = np.stack([ds[i][S.ACTION].numpy() for i in range(25)])
    assert np.allclose(actions[:10, :16], actions[0, :16])  # 1 s of closing: one target
    assert actions[10:, :16].std(axis=0).min() > 0.01  # 1.5 s of random actions
    card = (datasets["goals"] / "README.md").read_text()
    assert "goal pose" in card.lower() and "leg pointing straight at the wall" in card
    assert "25 frames are kept per" in card and "@inproceedings{hu2023reboot" in card


def test_freeze_provenance_stats_card_and_refreeze(datasets, tmp_path):
    import shutil

    from lerobot.datasets import LeRobotDataset

    from reboot_lerobot.data.freeze import checkpoint_sha256, freeze_rewards
    from reboot_lerobot.data.meta import read_reboot_meta

    root = tmp_path / "replay"
    shutil.copytree(datasets["replay"], root)
    ckpt = tmp_path / "ckpt.bin"
    ckpt.write_bytes(b"weights")
    seen = []

    def reward_fn(batch):
        seen.append(batch[S.image_key("palm")].shape)
        return batch[S.STATE][:, 0] * 0.0 + batch[S.image_key("palm")].mean(axis=(1, 2, 3)) / 255.0

    rec = freeze_rewards(root, reward_fn, {"checkpoint_id": "vice/pose_a", "sha256": checkpoint_sha256(ckpt)})
    assert rec["sha256"] == hashlib.sha256(b"ckpt.bin" + b"weights").hexdigest() and rec["num_rows"] == 12
    assert all(s[1:] == (3, SIZE, SIZE) for s in seen)  # uint8 CHW batches
    ds = LeRobotDataset("local/replay", root=root, video_backend="pyav")
    r = np.array([float(ds[i][S.REWARD]) for i in range(len(ds))])
    src = np.array([int(ds[i][S.REWARD_SOURCE]) for i in range(len(ds))])
    final = np.array([bool(ds[i][S.IS_FINAL_OBS]) for i in range(len(ds))])
    palm1 = ds[1][S.image_key("palm")].numpy().mean()
    assert abs(r[0] - palm1) < 1e-3  # row t's reward is the classifier on o_{t+1}
    assert (r[final] == 0).all() and (src[~final] == int(S.RewardSource.VICE_FROZEN)).all()
    stats = json.loads((root / "meta" / "stats.json").read_text())
    assert abs(stats[S.REWARD]["max"][0] - r.max()) < 1e-5 and stats[S.REWARD]["count"] == [14]
    assert read_reboot_meta(root)["reward_provenance"]["checkpoint_id"] == "vice/pose_a"
    card = (root / "README.md").read_text()
    assert "vice/pose_a" in card and rec["sha256"] in card
    with pytest.raises(RuntimeError, match="--refreeze=true"):
        freeze_rewards(root, reward_fn, {"checkpoint_id": "other"})
    rec2 = freeze_rewards(root, lambda b: np.ones(len(b[S.STATE])), checkpoint_id="other", content_hash="ff",
                          refreeze=True)
    assert rec2["previous"][0]["checkpoint_id"] == "vice/pose_a"
    assert "vice/pose_a" in (root / "README.md").read_text()  # the replaced classifier stays on record


def test_freeze_cli_with_a_vice_checkpoint(datasets, tmp_path, monkeypatch, capsys):
    import shutil

    from lerobot_policy_vice import ViceConfig, ViceRewardModel

    from reboot_lerobot.cli import freeze_rewards as freeze_cli

    root = tmp_path / "replay"
    shutil.copytree(datasets["replay"], root)
    ckpt = tmp_path / "vice"
    ViceRewardModel(ViceConfig(cameras=list(CAMERAS), image_size=SIZE, width_mult=0.25, hidden_dim=16,
                          device="cpu")).save_pretrained(ckpt)
    monkeypatch.setattr(sys, "argv", ["reboot-freeze-rewards", f"--root={root}", f"--checkpoint={ckpt}"])
    freeze_cli.main()
    rec = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rec["checkpoint_id"] == str(ckpt) and len(rec["sha256"]) == 64 and rec["reward_max"] <= 0.0
    with pytest.raises(RuntimeError, match="--refreeze=true"):
        freeze_cli.main()


def _tree_digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_offline_push_fails_at_once_and_leaves_the_copy_untouched(datasets, monkeypatch, capsys):
    import time

    from reboot_lerobot.cli import push as push_cli
    from reboot_lerobot.data.hub import HubOfflineError, push_dataset

    root = datasets["reset"]
    before = _tree_digest(root)
    t0 = time.perf_counter()
    with pytest.raises(HubOfflineError, match="HF_HUB_OFFLINE"):
        push_dataset(root, "someone/reboot_reset_demos")
    assert time.perf_counter() - t0 < 5.0
    monkeypatch.setattr(
        sys, "argv", ["reboot-push", f"--root={root}", "--repo_id=someone/reboot_reset_demos"]
    )
    with pytest.raises(SystemExit) as exit_info:
        push_cli.main()
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "offline" in err and "local copy is unchanged" in err
    assert _tree_digest(root) == before


def test_cards_render_for_every_kind(datasets):
    from reboot_lerobot.data.cards import build_card

    for root in datasets.values():
        text = (root / "README.md").read_text()
        assert (
            text.startswith("---") and "LeRobot" in text and "| `observation.state` | float32 | 19 |" in text
        )
        assert "REBOOT" in text and "meta/info.json" in text
    replay = (datasets["replay"] / "README.md").read_text()
    assert "final observation" in replay and "reward_source" in replay and "1 = ENV" in replay
    card = build_card(datasets["reset"], repo_id="someone/x")
    assert "t_pipe" in card.data.tags and "robotics" in card.data.task_categories


def test_prior_from_sim_replay(datasets):
    from reboot_lerobot.data.prior import PriorSource, PriorSpec, load_prior

    data = load_prior([PriorSource(root=str(datasets["replay"]), relabel=True)], PriorSpec(image_size=SIZE))
    assert len(data) == 12 and data.num_frames == 14 and data.truncated.sum() == 2
    obs, nxt = data.batch(np.arange(12))
    assert obs[S.image_key("palm")].dtype == np.uint8 and obs[S.image_key("palm")].shape == (
        12,
        3,
        SIZE,
        SIZE,
    )
    assert not np.array_equal(obs[S.STATE], nxt[S.STATE])


def test_stock_lerobot_train_on_reset_demos(datasets, tmp_path):
    out = tmp_path / "train"
    cmd = [
        str(Path(sys.executable).with_name("lerobot-train")),
        "--dataset.repo_id=local/reset",
        f"--dataset.root={datasets['reset']}",
        "--dataset.video_backend=pyav",
        "--policy.type=act",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--policy.pretrained_backbone_weights=null",
        "--policy.chunk_size=4",
        "--policy.n_action_steps=4",
        "--policy.dim_model=64",
        "--policy.n_heads=2",
        "--policy.dim_feedforward=128",
        "--policy.n_encoder_layers=1",
        "--policy.n_decoder_layers=1",
        "--policy.vision_backbone=resnet18",
        "--steps=3",
        "--batch_size=4",
        "--num_workers=0",
        "--log_freq=1",
        "--save_freq=3",
        f"--output_dir={out}",
        "--wandb.enable=false",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, env=os.environ, timeout=240)
    assert res.returncode == 0, res.stderr[-3000:]
    assert (out / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").exists()
