"""Hub conventions: branches and revisions, the v3.0 tag, the card's front matter against LeRobot's own, the
licence, re-pushes that replace old files, packing into LeRobot v3 files, and one reading of
HF_HUB_OFFLINE."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import yaml
from conftest import push, write_dataset

from reboot_lerobot.data import schemas as S


def _front_matter(text: str) -> dict:
    return yaml.safe_load(text.split("---\n")[1])


def test_a_branch_push_leaves_mains_tag_and_revisions_load(hub, local_datasets, repo_name, monkeypatch):
    from reboot_lerobot.data.reader import load_frames

    repo_id = push(monkeypatch, local_datasets["goal_images"], repo_name("branches"))
    repo = hub.repos[repo_id]
    tagged = repo.tags["v3.0"]
    push(monkeypatch, local_datasets["reset_demos"], repo_id, "--branch=more_demos")
    assert repo.tags["v3.0"] == tagged == repo.branches["main"]  # main and its tag untouched
    assert repo.branches["more_demos"] != tagged
    assert len(load_frames(repo_id=repo_id)[S.STATE]) == 6  # v3.0: the goal set
    assert len(load_frames(repo_id=repo_id, revision="more_demos")[S.STATE]) == 8  # the branch: the demos
    assert len(load_frames(repo_id=repo_id, revision=tagged)[S.STATE]) == 6  # a commit id
    # the same revisions through --prior's config and the VICE commands' dataset reference
    from reboot_lerobot.data.reader import resolve_root
    from reboot_lerobot.learner.prior_config import PriorSourceConfig
    from reboot_lerobot.rewards.frames import DatasetRef

    branch = resolve_root(PriorSourceConfig(repo_id=repo_id, revision="more_demos").to_source())
    assert branch == resolve_root(DatasetRef(repo_id=repo_id, revision="more_demos"))
    assert branch != resolve_root(DatasetRef(repo_id=repo_id))
    assert len(load_frames(root=branch)[S.STATE]) == 8


def test_card_front_matter_matches_lerobots_and_license_is_an_option(
    hub, local_datasets, repo_name, monkeypatch
):
    from lerobot.datasets import LeRobotDatasetMetadata
    from lerobot.datasets.utils import create_lerobot_dataset_card

    from reboot_lerobot.data.cards import build_card

    root = local_datasets["replay"]
    info = LeRobotDatasetMetadata("alice/x", root=root).info
    stock = create_lerobot_dataset_card(tags=None, dataset_info=info, license="apache-2.0", repo_id="alice/x")
    ours = build_card(root, repo_id="alice/x")
    assert sorted(ours.data.to_dict()) == sorted(stock.data.to_dict())  # what LeRobot's push_to_hub writes
    for key in ("license", "task_categories", "configs"):
        assert ours.data.to_dict()[key] == stock.data.to_dict()[key]
    assert set(stock.data.tags) <= set(ours.data.tags)

    repo_id = push(monkeypatch, root, repo_name("licensed"), "--license=cc-by-4.0")
    card = _front_matter(hub.files(repo_id, "v3.0")["README.md"].decode())
    assert card["license"] == "cc-by-4.0" and "reboot" in card["tags"]


def test_a_repush_replaces_old_files_and_packs_episodes(hub, local_datasets, repo_name, monkeypatch):
    from lerobot.datasets import LeRobotDataset

    root = local_datasets["replay"]
    repo_id = push(monkeypatch, root, repo_name("repush"))
    repo = hub.repos[repo_id]
    stale = dict(repo.commits[repo.branches["main"]])
    # an older layout's file
    stale["data/chunk-000/file-007.parquet"] = stale["data/chunk-000/file-000.parquet"]
    repo.branches["main"] = repo.commit(stale, "an older push")
    push(monkeypatch, root, repo_id)
    files = hub.files(repo_id, "v3.0")
    assert "data/chunk-000/file-007.parquet" not in files and repo.tags["v3.0"] == repo.branches["main"]
    local = sum(1 for p in root.rglob("*.parquet"))
    assert sum(p.endswith(".parquet") for p in files) == 3 < local  # data, episodes index, tasks
    assert LeRobotDataset(repo_id, video_backend="pyav").num_frames == 12  # no row twice


def test_pack_rotates_files_like_lerobot(local_datasets, tmp_path):
    import json
    import shutil

    from reboot_lerobot.data.pack import _bins, pack_dataset, verify_packed

    sizes = {(0, i): s for i, s in enumerate([40, 40, 40, 150, 10])}
    mapping = _bins(list(sizes), sizes.get, cap_mb=100, chunks_size=2)
    assert list(mapping.values()) == [(0, 0), (0, 0), (0, 1), (1, 0), (1, 1)]

    src = tmp_path / "small_files"  # caps so small that every episode gets its own file, 2 files per chunk
    shutil.copytree(local_datasets["replay"], src)
    info = json.loads((src / "meta/info.json").read_text())
    (src / "meta/info.json").write_text(json.dumps({**info, "data_files_size_in_mb": 1e-4, "chunks_size": 2}))
    report = pack_dataset(src, tmp_path / "packed")
    assert [f for f in report.files if f.startswith("data/")] == [
        "data/chunk-000/file-000.parquet",
        "data/chunk-000/file-001.parquet",
        "data/chunk-001/file-000.parquet",
    ]
    verify_packed(src, tmp_path / "packed", "local/small_files")


def test_a_video_dataset_packs_and_reads_back(tmp_path):
    from reboot_lerobot.data.pack import pack_dataset, verify_packed

    src = write_dataset(tmp_path / "video", S.reset_demo_features(32, storage="video"),
                 {"kind": "reset_demos", "object": "t_pipe"}, 3, 3, "t_pipe")
    report = pack_dataset(src, tmp_path / "packed")
    assert [f for f in report.files if f.startswith("videos/")] == [
        f"videos/{S.image_key(c)}/chunk-000/file-000.mp4" for c in ("overhead", "palm")]
    verify_packed(src, tmp_path / "packed", "local/video")  # every sampled frame as in the source
    episodes = pq.read_table(tmp_path / "packed/meta/episodes/chunk-000/file-000.parquet").to_pydict()
    starts = episodes[f"videos/{S.image_key('palm')}/from_timestamp"]
    assert np.allclose(starts, [0.0, 0.3, 0.6], atol=1e-6)


def test_hf_hub_offline_is_read_as_huggingface_hub_reads_it(monkeypatch):
    """One reading everywhere: huggingface_hub's own (so HF_HUB_OFFLINE=false is online, as for the Hub
    client)."""
    import importlib

    from huggingface_hub import constants
    from lerobot_policy_vice.modeling_vice import hub_offline as vice_offline

    from reboot_lerobot.data.hub_errors import hub_offline

    try:
        for value, expect in [("1", True), ("true", True), ("ON", True), ("0", False), ("false", False),
                              ("", False)]:
            monkeypatch.setenv("HF_HUB_OFFLINE", value)
            importlib.reload(constants)  # what a fresh process reads at import
            assert (hub_offline(), vice_offline(), constants.is_offline_mode()) == (expect,) * 3, value
    finally:
        monkeypatch.undo()
        importlib.reload(constants)


def test_reboot_push_as_a_command_with_hf_hub_offline_false(hub, local_datasets, repo_name):
    """The installed command, reading HF_ENDPOINT / HF_TOKEN / HF_HUB_OFFLINE=false from its environment."""
    repo_id = repo_name("cli")
    exe = [sys.executable, "-m", "reboot_lerobot.cli.push", f"--root={local_datasets['goal_images']}",
           f"--repo_id={repo_id}", "--tags=[sim]"]
    out = subprocess.run(
        exe, env=hub.env(HF_HUB_OFFLINE="false"), capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith(f"/datasets/{repo_id}")
    assert "sim" in _front_matter(hub.files(repo_id, "v3.0")["README.md"].decode())["tags"]
