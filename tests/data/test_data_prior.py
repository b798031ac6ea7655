"""Prior loading: compatibility errors that name the mismatch and the fix, uniform subsampling, the
relabel/frozen mark, Hub-cache resolution by repo_id, and agreement with stock LeRobot reads."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from fakes.replay_datasets import write_replay_dataset

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.prior import PriorSource, PriorSpec, load_prior
from reboot_lerobot.data.reader import load_frames
from reboot_lerobot.data.writer import EpisodeWriter


@pytest.fixture(scope="module")
def prior_root(tmp_path_factory) -> Path:
    return write_replay_dataset(tmp_path_factory.mktemp("prior") / "a")


def test_load_all_matches_stock_reads(prior_root):
    from lerobot.datasets import LeRobotDataset

    data = load_prior([PriorSource(root=str(prior_root))], PriorSpec(image_size=16))
    assert len(data) == 30 and data.num_frames == 33
    s = data.observations[S.STATE][:, 0]
    assert np.array_equal(s[data.next_obs_index], s[data.obs_index] + 1)  # next obs = the following row
    assert np.array_equal(data.rewards, s[data.obs_index]) and np.array_equal(
        data.actions[:, 0], data.rewards
    )
    assert data.terminated.sum() == 1 and data.truncated.sum() == 2 and not data.relabel.any()
    ds = LeRobotDataset("local/prior", root=prior_root, video_backend="pyav")
    for row in (0, 12, 32):
        stock = (ds[row][S.image_key("palm")].numpy() * 255).round().astype(np.uint8)
        assert np.array_equal(stock, data.observations[S.image_key("palm")][row])


def test_uniform_subsample_decodes_only_needed_frames(prior_root):
    data = load_prior([PriorSource(root=str(prior_root), relabel=True)], PriorSpec(image_size=16),
                      num_transitions=8, rng=3)
    assert len(data) == 8 and data.num_frames <= 16 and data.relabel.all()
    firsts = [load_prior([PriorSource(root=str(prior_root))], PriorSpec(image_size=16), num_transitions=1,
                         rng=i).rewards[0] for i in range(40)]
    assert len(set(firsts)) > 15  # draws spread over the whole dataset
    with pytest.raises(ValueError, match="hold only 30"):
        load_prior([PriorSource(root=str(prior_root))], PriorSpec(image_size=16), num_transitions=31)


def test_two_sources_pooled_and_marked(prior_root, tmp_path):
    other = write_replay_dataset(tmp_path / "b", episodes=1, source=S.RewardSource.VICE_LIVE)
    data = load_prior([PriorSource(root=str(prior_root)), PriorSource(root=str(other), relabel=True,
                                                                       num_transitions=4)],
                      PriorSpec(image_size=16))
    assert len(data) == 34 and (data.source == 1).sum() == 4
    assert np.array_equal(data.relabel, data.source == 1)
    # A frozen (other-object) source whose rewards were never frozen is refused, with the fix.
    with pytest.raises(ValueError, match="reboot-freeze-rewards"):
        load_prior([PriorSource(root=str(other), relabel=False)], PriorSpec(image_size=16))


@pytest.mark.parametrize(("kwargs", "spec", "message"), [
    ({"cameras": ("overhead",)}, {}, r"cameras \['overhead'\] != expected \['overhead', 'palm'\]"),
    ({}, {"image_size": 32}, r"'overhead' is 16x16, expected 32x32 \(set image_size=16"),
    ({"action_dim": 19}, {}, r"action dim 19 != expected 16"),
    ({"fps": 15}, {}, r"fps 15 != expected 10"),
    ({}, {"state_dim": 22}, r"state dim 19 != expected 22"),
])
def test_mismatch_errors_name_field_and_fix(tmp_path, kwargs, spec, message):
    root = write_replay_dataset(tmp_path / "x", episodes=1, steps=2, **kwargs)
    with pytest.raises(ValueError, match=message) as err:
        load_prior([PriorSource(root=str(root))], PriorSpec(**{"image_size": 16, **spec}))
    assert str(root) in str(err.value)


def test_goal_images_are_not_prior_data(tmp_path):
    feats = S.goal_features(16)
    with EpisodeWriter(tmp_path / "g", "local/g", feats, background=False, card=False) as w:
        w.add_frame({S.STATE: np.zeros(19, np.float32), S.ACTION: np.zeros(19, np.float32),
                     S.GOAL_ROUND: np.array([0]), S.image_key("overhead"): np.zeros((16, 16, 3), np.uint8),
                     S.image_key("palm"): np.zeros((16, 16, 3), np.uint8), "task": "t_pipe"})
        w.save_episode()
    with pytest.raises(ValueError, match="not a replay dataset"):
        load_prior([PriorSource(root=str(tmp_path / "g"))], PriorSpec(image_size=16, action_dim=19))
    frames = load_frames(root=tmp_path / "g")
    assert frames[S.image_key("palm")].shape == (1, 3, 16, 16) and frames[S.STATE].shape == (1, 19)


def test_repo_id_resolves_from_the_hub_cache(prior_root):
    """A dataset downloaded before sits in LeRobot's Hub cache (snapshots/<rev>, refs/v3.0); offline, it
    loads."""
    from lerobot.utils import constants


    cache = Path(constants.HF_LEROBOT_HUB_CACHE)
    repo = cache / "datasets--someone--reboot_replay_t_pipe"
    commit = "0" * 40
    shutil.copytree(prior_root, repo / "snapshots" / commit)
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "v3.0").write_text(commit)
    data = load_prior([PriorSource(repo_id="someone/reboot_replay_t_pipe")], PriorSpec(image_size=16),
                      num_transitions=5, rng=0)
    assert len(data) == 5 and data.source_names == ["someone/reboot_replay_t_pipe"]
    with pytest.raises(FileNotFoundError, match="neither at .* nor in the Hub cache"):
        load_prior([PriorSource(repo_id="someone/not_downloaded")], PriorSpec(image_size=16))


def test_a_prior_without_truncation_flags_never_counts_an_episode_end_as_a_failure(
    prior_root, tmp_path, caplog
):
    """Without next.truncated a time limit cannot be told from a failure; the learner values a failure (a
    drop) below everything, so such episode ends are loaded as time limits (they bootstrap), with a
    warning."""
    import json

    import pyarrow.parquet as pq

    root = tmp_path / "no_trunc"
    shutil.copytree(prior_root, root)
    for f in (root / "data").rglob("*.parquet"):
        table = pq.read_table(f)
        pq.write_table(table.drop_columns([S.TRUNCATED]), f)
    info = json.loads((root / "meta" / "info.json").read_text())
    del info["features"][S.TRUNCATED]
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    with caplog.at_level("WARNING"):
        data = load_prior([PriorSource(root=str(root))], PriorSpec(image_size=16))
    assert not data.terminated.any() and data.truncated.sum() == 3
    assert "treated as time limits" in caplog.text
