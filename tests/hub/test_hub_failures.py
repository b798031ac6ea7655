"""Every way loading or pushing can fail against the Hub ends in one error naming the dataset, the revision
and the fix: a private repo without (or with another user's) token, an untagged repo, a wrong id, a wrong
revision, the network down, offline with an empty cache."""

from __future__ import annotations

import pytest
from conftest import OTHER_TOKEN, TOKEN, offline, push, tree_digest

from reboot_lerobot.data.hub_errors import DatasetNotCachedError, HubDatasetError


def _frames(repo_id: str, revision: str | None = None):
    from reboot_lerobot.data.reader import load_frames

    return load_frames(repo_id=repo_id, revision=revision)


def test_a_private_repo_needs_its_owners_token(hub, local_datasets, repo_name, monkeypatch):
    repo_id = push(monkeypatch, local_datasets["goal_images"], repo_name("private"), "--private=true")
    assert hub.repos[repo_id].private
    monkeypatch.delenv("HF_TOKEN")
    with pytest.raises(HubDatasetError, match=rf"{repo_id}.*'v3.0'.*private.*HF_TOKEN"):
        _frames(repo_id)
    monkeypatch.setenv("HF_TOKEN", OTHER_TOKEN)
    with pytest.raises(HubDatasetError, match="no such dataset repo, or it is private"):
        _frames(repo_id)
    monkeypatch.setenv("HF_TOKEN", "hf_not_a_token")
    with pytest.raises(HubDatasetError, match=r"refused the token \(401\).*hf auth login"):
        _frames(repo_id)
    monkeypatch.setenv("HF_TOKEN", TOKEN)
    assert len(_frames(repo_id)["observation.state"]) == 6


def test_an_untagged_repo_is_explained_and_main_reads_it(hub, local_datasets, repo_name, monkeypatch):
    """Stock LeRobot refuses a repo without a version tag (MISSING_VERSION_TAG_MESSAGE); so do we, saying
    how."""
    tagged = push(monkeypatch, local_datasets["goal_images"], repo_name("tagged"))
    untagged = repo_name("untagged")
    hub.add_repo(untagged, hub.files(tagged, "v3.0"))  # uploaded by hand, no v3.0 tag
    with pytest.raises(
        HubDatasetError, match=rf"{untagged}.*'v3.0'.*no LeRobot version tag.*revision='main'"
    ):
        _frames(untagged)
    assert len(_frames(untagged, revision="main")["observation.state"]) == 6


def test_a_wrong_id_or_revision(hub, local_datasets, repo_name, monkeypatch, capsys):
    with pytest.raises(
        HubDatasetError, match=r"'alice/no_such_set' \(revision 'v3.0'\): no such dataset repo"
    ):
        _frames("alice/no_such_set")
    repo_id = push(monkeypatch, local_datasets["goal_images"], repo_name("rev"))
    with pytest.raises(HubDatasetError, match=r"revision 'no-such-branch'.*no such branch, tag or commit"):
        _frames(repo_id, revision="no-such-branch")
    capsys.readouterr()
    with pytest.raises(SystemExit):  # someone else's namespace
        push(monkeypatch, local_datasets["goal_images"], "bob/not_yours")
    err = capsys.readouterr().err
    assert "'bob/not_yours' (revision 'main')" in err and "no write access (403)" in err


def test_the_network_down(hub, local_datasets, repo_name, monkeypatch, capsys):
    cached = push(monkeypatch, local_datasets["goal_images"], repo_name("cached"))
    _frames(cached)  # into the cache
    hub.stop()
    assert len(_frames(cached)["observation.state"]) == 6  # the cache serves it
    with pytest.raises(
        DatasetNotCachedError, match=r"'alice/never_seen' \(revision 'v3.0'\).*cannot be reached"
    ):
        _frames("alice/never_seen")
    root = local_datasets["replay"]
    before = tree_digest(root)
    with pytest.raises(SystemExit) as exit_info:
        push(monkeypatch, root, repo_name("down"))
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and len(err.strip().splitlines()) == 1  # one line, no traceback
    assert "cannot push dataset" in err and "(revision 'main')" in err and "cannot be reached" in err
    assert "local copy is unchanged" in err and tree_digest(root) == before


def test_offline_with_an_empty_cache(hub, monkeypatch):
    offline(monkeypatch)
    with pytest.raises(FileNotFoundError, match=r"'alice/not_cached' \(revision 'v3.0'\).*HF_HUB_OFFLINE"):
        _frames("alice/not_cached")
    assert hub.requests == []  # offline never asks the Hub


def test_a_dataset_being_written_is_not_pushed(hub, local_datasets, repo_name, monkeypatch, tmp_path, capsys):
    import shutil

    from reboot_lerobot.data.writer_lock import acquire

    root = tmp_path / "goals"
    shutil.copytree(local_datasets["goal_images"], root)
    with acquire(root, flag="--root"):  # what a live EpisodeWriter holds
        before = tree_digest(root)
        with pytest.raises(SystemExit):
            push(monkeypatch, root, repo_name("busy"))
        assert "is being written" in capsys.readouterr().err and tree_digest(root) == before
    assert hub.repos == {}  # refused before any request
