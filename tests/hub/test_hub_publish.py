"""Publish each dataset kind with `reboot-push` to the loopback Hub, load it back by repo id with stock
LeRobot and with the project's loaders, train from the downloaded copies, and again offline from the cache."""

from __future__ import annotations

import numpy as np
import yaml
from conftest import offline, push, tree_digest

from reboot_lerobot.data import schemas as S


def _front_matter(text: str) -> dict:
    return yaml.safe_load(text.split("---\n")[1])


def test_publish_each_kind_and_load_it_back(hub, local_datasets, repo_name, monkeypatch, capsys):
    from lerobot.datasets import LeRobotDataset

    from reboot_lerobot.data.prior import PriorSource, PriorSpec, load_prior
    from reboot_lerobot.data.reader import load_frames
    from reboot_lerobot.rewards.frames import DatasetRef, load_split

    repos = {}
    for kind, root in local_datasets.items():
        before = tree_digest(root)
        repos[kind] = push(monkeypatch, root, repo_name(kind))
        assert capsys.readouterr().out.strip() == f"{hub.url}/datasets/{repos[kind]}"
        assert tree_digest(root) == before  # the push only read the local copy

        repo = hub.repos[repos[kind]]
        assert repo.tags["v3.0"] == repo.branches["main"]  # v3.0 tags the commit that holds the REBOOT card
        files = hub.files(repos[kind], "v3.0")
        card = files["README.md"].decode()
        assert "REBOOT" in card and _front_matter(card)["license"] == "apache-2.0"
        # packed as LeRobot v3 does: every episode in one data file and one episode-index file
        assert [p for p in files if p.startswith("data/")] == ["data/chunk-000/file-000.parquet"]
        assert [p for p in files if p.startswith("meta/episodes/")] == [
            "meta/episodes/chunk-000/file-000.parquet"
        ]
        local_files = [p for p in before if p.startswith("data/")]
        assert len(local_files) >= 2  # the writer's per-episode files

        ds = LeRobotDataset(repos[kind], video_backend="pyav")  # stock LeRobot, by repo id, from the Hub
        local = LeRobotDataset("local/x", root=root, video_backend="pyav")
        assert (ds.meta.total_episodes, ds.num_frames) == (local.meta.total_episodes, local.num_frames)
        assert np.array_equal(
            ds[ds.num_frames - 1][S.STATE].numpy(), local[local.num_frames - 1][S.STATE].numpy()
        )

    prior = load_prior([PriorSource(repo_id=repos["replay"], relabel=True)], PriorSpec(image_size=32))
    assert len(prior) == 9 and prior.source_names == [repos["replay"]]
    goals = load_frames(repo_id=repos["goal_images"])
    assert goals[S.image_key("palm")].shape == (6, 3, 32, 32)
    negatives = load_split(DatasetRef(repo_id=repos["replay"]), [S.image_key("palm")], 0.3,
                           np.random.default_rng(0), exclude_successes=True)
    assert len(negatives) > 0

    # The same offline, from the cache, with the server gone.
    hub.stop()
    offline(monkeypatch)
    assert (
        len(load_prior([PriorSource(repo_id=repos["replay"], relabel=True)], PriorSpec(image_size=32))) == 9
    )
    assert load_frames(repo_id=repos["goal_images"])[S.STATE].shape == (6, 19)
    # Stock LeRobot 0.6.1 asks the Hub for refs even with a filled cache; given the cached snapshot, it reads
    # it.
    from reboot_lerobot.data.hub_fetch import download_dataset

    snapshot = download_dataset(repos["reset_demos"])
    assert LeRobotDataset(repos["reset_demos"], root=snapshot, video_backend="pyav").num_frames == 8


def test_train_the_reset_policy_from_a_hub_dataset_offline(
    hub, local_datasets, repo_name, monkeypatch, tmp_path
):
    """`reboot-train-reset \
        --dataset.repo_id=...`: downloaded once online, then trained offline from the cache."""
    from reboot_lerobot.cli.train_reset import ResetDemosConfig, TrainResetConfig
    from reboot_lerobot.cli.train_reset import run as train

    repo_id = push(monkeypatch, local_datasets["reset_demos"], repo_name("reset"))
    cfg = TrainResetConfig(dataset=ResetDemosConfig(repo_id=repo_id), which="single", object="t_pipe",
                           output_dir=tmp_path / "p", steps=2, batch_size=2, torch_threads=1, num_workers=0)
    snapshot = cfg.dataset.local_root()  # the download
    hub.stop()
    offline(monkeypatch)  # lerobot-train's subprocess inherits HF_HUB_OFFLINE=1
    assert cfg.dataset.local_root() == snapshot
    summary = train(cfg)
    assert summary["repo_id"] == repo_id and summary["dataset"] == str(snapshot)
    run = summary["runs"]["single_object_t_pipe"]
    assert run["episodes"] == [0, 1] and run["last_loss"] is not None


def test_train_vice_from_hub_datasets_offline(hub, local_datasets, repo_name, monkeypatch, tmp_path, capsys):
    """`reboot-train-vice --goal.repo_id=... --negatives=[{repo_id: ...}]`, offline from the cache."""
    import json
    import sys

    from reboot_lerobot.cli import train_vice
    from reboot_lerobot.data.hub_fetch import download_dataset

    goals = push(monkeypatch, local_datasets["goal_images"], repo_name("vice_goals"))
    replay = push(monkeypatch, local_datasets["replay"], repo_name("vice_negatives"))
    for repo_id in (goals, replay):
        download_dataset(repo_id)
    capsys.readouterr()
    hub.stop()
    offline(monkeypatch)
    monkeypatch.setattr(sys, "argv", [
        "reboot-train-vice", f"--goal.repo_id={goals}", f"--negatives=[{{repo_id: {replay}}}]",
        "--cameras=[overhead]", f"--output_dir={tmp_path / 'vice'}", "--steps=2", "--goals_per_batch=4",
        "--replay_per_batch=4", "--width_mult=0.25", "--holdout_fraction=0.5"])
    train_vice.main()
    assert "checkpoint" in json.loads(capsys.readouterr().out.strip().splitlines()[-1])
