"""Replay buffers: frames stored once (no duplicated next observation), ring eviction never serves a stale
frame, exact prior/online batch composition, plain RLPD without prior data, and a prior buffer seeded from a
LeRobot replay dataset written by the data layer (frozen rewards kept, same-object rows relabelled)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.prior import PriorSource, PriorSpec, load_prior
from reboot_lerobot.data.writer import EpisodeWriter, ReplayWriter
from reboot_lerobot.learner.buffer import MixedSampler, ReplayBuffer
from reboot_lerobot.learner.rlpd import relabel_rewards

IMG = "observation.images.cam"
SPEC = {"observation.state": ((2,), np.dtype(np.float32)), IMG: ((3, 4, 4), np.dtype(np.uint8))}


def _obs(t: float) -> dict[str, np.ndarray]:
    return {
        "observation.state": np.array([t, -t], np.float32),
        IMG: np.full((3, 4, 4), int(t) % 256, np.uint8),
    }


def _run_episode(buf: ReplayBuffer, start: int, length: int, terminal: bool) -> None:
    for t in range(start, start + length):
        last = t == start + length - 1
        buf.add_transition(_obs(t), [t, 0.0], float(t), _obs(t + 1), terminated=last and terminal,
                           truncated=last and not terminal)


def _check_consistent(buf: ReplayBuffer) -> None:
    """Every stored transition t reads obs t and next obs t + 1 (state encodes t)."""
    batch = buf.gather((buf._t_start + np.arange(len(buf))) % buf.capacity)
    s, ns = (
        batch["observations"]["observation.state"][:, 0],
        batch["next_observations"]["observation.state"][:, 0],
    )
    assert torch.equal(ns, s + 1)
    assert torch.equal(batch["rewards"], s) and torch.equal(batch["actions"][:, 0], s)
    assert torch.equal(batch["observations"][IMG][:, 0, 0, 0], (s % 256).to(torch.uint8))


def test_frames_stored_once_per_transition():
    buf = ReplayBuffer(100, SPEC, action_dim=2)
    _run_episode(buf, 0, 10, terminal=True)
    _run_episode(buf, 100, 10, terminal=False)
    assert len(buf) == 20 and buf._f_size == 22  # T + 1 frames per episode, not 2T
    _check_consistent(buf)
    episode = {k: np.stack([_obs(t)[k] for t in range(200, 206)]) for k in SPEC}
    buf.add_episode(episode, np.stack([[t, 0.0] for t in range(200, 205)]), np.arange(200, 205.0),
                    np.zeros(5, bool), np.array([0, 0, 0, 0, 1], bool), relabel=True)
    assert len(buf) == 25 and buf._f_size == 28 and buf.relabel.sum() == 5
    _check_consistent(buf)


def test_ring_eviction_never_serves_stale_frames():
    buf = ReplayBuffer(capacity=16, frame_spec=SPEC, action_dim=2, frame_capacity=18)
    for ep in range(12):
        _run_episode(buf, 1000 * ep, length=1 + ep % 5, terminal=ep % 2 == 0)
        _check_consistent(buf)
        assert len(buf) <= 16
    assert len(buf) >= 10  # most of the capacity still in use


def test_bytes_per_transition_close_to_one_observation():
    spec = {"observation.state": ((40,), np.dtype(np.float32)), IMG: ((3, 64, 64), np.dtype(np.uint8))}
    buf = ReplayBuffer(10_000, spec, action_dim=16)
    raw = 40 * 4 + 3 * 64 * 64
    assert buf.nbytes / buf.capacity <= 1.1 * raw


def test_bad_input_names_the_field():
    buf = ReplayBuffer(10, SPEC, action_dim=2)
    bad = _obs(0)
    bad[IMG] = np.zeros((4, 4, 3), np.uint8)
    with pytest.raises(ValueError, match=r"observation\['observation.images.cam'\] has shape \(4, 4, 3\)"):
        buf.add_transition(bad, [0, 0], 0.0, _obs(1), False, False)
    with pytest.raises(ValueError, match="action has 3 values"):
        buf.add_transition(_obs(0), [0, 0, 0], 0.0, _obs(1), False, False)
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(10, SPEC, action_dim=2).sample(4)


def test_mixed_batches_are_exactly_half_prior():
    online, prior = ReplayBuffer(100, SPEC, 2), ReplayBuffer(100, SPEC, 2)
    _run_episode(online, 0, 20, terminal=False)
    _run_episode(prior, 500, 20, terminal=False)
    sampler = MixedSampler(online, prior)
    rng = np.random.default_rng(0)
    for n in (256, 1024, 7):
        batch = sampler.sample(n, rng)
        s = batch["observations"]["observation.state"][:, 0]
        assert batch["is_prior"].sum() == round(n / 2) and len(s) == n
        assert torch.equal(batch["is_prior"], s >= 500)  # the flag says where each row came from
    quarter = MixedSampler(online, prior, prior_fraction=0.25).sample(256, rng)
    assert quarter["is_prior"].sum() == 64
    plain = MixedSampler(online, None).sample(256, rng)  # plain RLPD: no prior data
    assert not plain["is_prior"].any() and (plain["observations"]["observation.state"][:, 0] < 500).all()
    assert not MixedSampler(online, prior, prior_fraction=0.0).sample(64, rng)["is_prior"].any()
    with pytest.raises(ValueError, match="online buffer is empty"):
        MixedSampler(ReplayBuffer(10, SPEC, 2), prior).sample(8, rng)


def _write_replay(root: Path, steps: int = 6, episodes: int = 3) -> Path:
    feats = S.replay_features(16, cameras=("overhead",), action_dim=16)
    rng = np.random.default_rng(0)
    with EpisodeWriter(root, "local/rlpd_prior", feats, fps=10, background=False, card=False,
                       reboot_meta={"kind": "replay"}) as w:
        rw = ReplayWriter(w, "t_pipe")
        for ep in range(episodes):
            def obs(t, ep=ep):
                return {S.STATE: np.full(19, 100 * ep + t, np.float32),
                        S.image_key("overhead"): rng.integers(0, 255, (16, 16, 3), dtype=np.uint8)}
            for t in range(steps):
                rw.add_step(obs(t), np.full(16, 0.01 * t), float(100 * ep + t),
                            reward_source=S.RewardSource.VICE_FROZEN)
            rw.end_episode(obs(steps), terminated=ep == 0, truncated=ep != 0)
    return root


def test_prior_buffer_seeded_from_a_lerobot_dataset(tmp_path):
    root = _write_replay(tmp_path / "prior")
    other = _write_replay(tmp_path / "same_object", episodes=1)
    data = load_prior([PriorSource(root=str(root)), PriorSource(root=str(other), relabel=True)],
                      PriorSpec(cameras=("overhead",), image_size=16))
    prior = ReplayBuffer.from_prior(data)
    assert len(prior) == 24 and prior.relabel.sum() == 6
    assert prior.frames[S.image_key("overhead")].dtype == np.uint8
    assert prior.frames[S.image_key("overhead")].shape[1:] == (3, 16, 16)  # CHW
    assert prior._f_size == data.num_frames == 24 + 4  # one extra final-observation row per episode
    assert prior.nbytes < 2 * (prior.frames[S.image_key("overhead")].nbytes + prior.frames[S.STATE].nbytes)

    batch = prior.sample(512, np.random.default_rng(0))
    s = batch["observations"][S.STATE][:, 0]
    assert torch.equal(batch["next_observations"][S.STATE][:, 0], s + 1)  # next obs = the following row
    assert torch.equal(batch["rewards"], s)  # frozen rewards as stored
    assert int(batch["terminated"].sum()) > 0 and int(batch["truncated"].sum()) > 0
    assert not (batch["terminated"] & batch["truncated"]).any()

    def reward_fn(obs):
        return -obs[S.STATE][:, 0]

    out = relabel_rewards(batch, reward_fn)
    rel = batch["relabel"]
    assert rel.any() and (~rel).any()
    assert torch.equal(out["rewards"][rel], -batch["next_observations"][S.STATE][rel, 0])  # live reward on o'
    assert torch.equal(out["rewards"][~rel], batch["rewards"][~rel])  # frozen rows untouched

    online = ReplayBuffer(100, prior.frame_spec, action_dim=16)
    episode = {k: np.repeat(v[:1], 4, axis=0) for k, v in prior.frames.items()}
    online.add_episode(episode, np.zeros((3, 16)), np.zeros(3), np.zeros(3, bool), np.array([0, 0, 1], bool))
    mixed = MixedSampler(online, prior).sample(256, np.random.default_rng(1))
    assert mixed["is_prior"].sum() == 128
    with pytest.raises(KeyError, match="lacks observation keys"):
        ReplayBuffer.from_prior(data, keys=[S.STATE, "observation.images.palm"])
