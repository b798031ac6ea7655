"""The relabel cache scores each stored frame once per classifier version and gives the uncached rewards:
through RLPD's mixed batches (prior + online), across ring-buffer overwrites and classifier steps, with the
real VICE classifier."""

from __future__ import annotations

import numpy as np
import torch

from reboot_lerobot.learner.buffer import MixedSampler, ReplayBuffer
from reboot_lerobot.learner.relabel_cache import FrameRewardCache
from reboot_lerobot.learner.rlpd import relabel_rewards

IMG = "observation.images.cam"
SPEC = {IMG: ((3, 8, 8), np.dtype(np.uint8))}


class CountingReward:
    """A reward of the pixels whose value depends on a version (as a classifier's does on its weights)."""

    def __init__(self) -> None:
        self.version = 0
        self.scored = 0

    def __call__(self, next_obs: dict[str, np.ndarray]) -> np.ndarray:
        self.scored += len(next_obs[IMG])
        return next_obs[IMG].reshape(len(next_obs[IMG]), -1).mean(1).astype(np.float32) / 255 - self.version


def _fill(
    buf: ReplayBuffer, episodes: int, length: int, rng: np.random.Generator, relabel: bool = True
) -> None:
    for _ in range(episodes):
        frames = {IMG: rng.integers(0, 256, (length + 1, 3, 8, 8), dtype=np.uint8)}
        buf.add_episode(frames, np.zeros((length, 2), np.float32), np.zeros(length, np.float32),
                        np.zeros(length, bool), np.eye(1, length, length - 1, dtype=bool)[0], relabel=relabel)


def _expected(batch: dict, fn: CountingReward) -> torch.Tensor:
    truth = torch.from_numpy(fn({IMG: batch["next_observations"][IMG].numpy()}))
    return torch.where(batch["relabel"], truth, batch["rewards"])


def test_cached_rewards_equal_uncached_and_each_frame_is_scored_once_per_version() -> None:
    rng = np.random.default_rng(0)
    online, prior = ReplayBuffer(400, SPEC, 2), ReplayBuffer(400, SPEC, 2)
    _fill(online, 5, 20, rng)
    _fill(prior, 5, 20, rng)
    fn = CountingReward()
    cache = FrameRewardCache(fn, lambda: fn.version)
    sampler = MixedSampler(online, prior)
    gen = np.random.default_rng(1)
    for version in range(3):
        fn.version = version
        scored_before = fn.scored
        for _ in range(20):
            batch = sampler.sample(64, gen, minibatches=4)
            got = relabel_rewards(batch, cache)["rewards"]
            fn_scored = fn.scored
            assert torch.equal(got, _expected(batch, fn))
            fn.scored = fn_scored  # the check's own scoring does not count
        # 1280 relabelled draws, but never more scores than there are frames (2 x 5 x 21) in this version
        assert 0 < fn.scored - scored_before <= 2 * 5 * 21
    assert cache.stats()["relabel/cache_hit_rate"] > 0.5


def test_a_slot_overwritten_by_the_ring_is_scored_again() -> None:
    rng = np.random.default_rng(2)
    buf = ReplayBuffer(capacity=30, frame_spec=SPEC, action_dim=2, frame_capacity=32)
    fn = CountingReward()
    cache = FrameRewardCache(fn, lambda: fn.version)
    gen = np.random.default_rng(3)
    # 12 episodes of 10 steps through 32 frame slots: every slot is rewritten several times
    for _ in range(12):
        _fill(buf, 1, 10, rng)
        batch = buf.sample(50, gen)
        assert torch.equal(relabel_rewards(batch, cache)["rewards"], _expected(batch, fn))


def test_rows_not_flagged_for_relabelling_keep_their_reward() -> None:
    rng = np.random.default_rng(4)
    buf = ReplayBuffer(100, SPEC, 2)
    _fill(buf, 2, 10, rng, relabel=False)
    _fill(buf, 2, 10, rng, relabel=True)
    fn = CountingReward()
    batch = buf.sample(80, np.random.default_rng(5))
    out = relabel_rewards(batch, FrameRewardCache(fn, lambda: 0))["rewards"]
    assert torch.equal(out[~batch["relabel"]], batch["rewards"][~batch["relabel"]])
    assert fn.scored <= int(batch["relabel"].sum())


def test_real_vice_classifier_cached_rewards_match_and_follow_its_steps() -> None:
    from lerobot_policy_vice import ViceConfig, ViceRewardModel

    from reboot_lerobot.rewards import ViceTrainer

    key = "observation.images.overhead"
    spec = {key: ((3, 32, 32), np.dtype(np.uint8))}
    rng = np.random.default_rng(6)
    buf = ReplayBuffer(200, spec, 2)
    for _ in range(4):
        frames = {key: rng.integers(0, 256, (21, 3, 32, 32), dtype=np.uint8)}
        buf.add_episode(frames, np.zeros((20, 2), np.float32), np.zeros(20, np.float32), np.zeros(20, bool),
                        np.eye(1, 20, 19, dtype=bool)[0], relabel=True)
    trainer = ViceTrainer(
        ViceRewardModel(ViceConfig(cameras=["overhead"], image_size=32, device="cpu")), seed=0
    )
    version = [0]
    cache = FrameRewardCache(trainer.reward, lambda: version[0])
    gen = np.random.default_rng(7)
    for _ in range(2):
        for _ in range(3):
            batch = buf.sample(48, gen)
            got = relabel_rewards(batch, cache)["rewards"]
            want = trainer.reward({key: batch["next_observations"][key].numpy()})
            np.testing.assert_allclose(got.numpy(), want, rtol=1e-4, atol=1e-5)
        goal = {key: torch.from_numpy(rng.integers(0, 256, (8, 3, 32, 32), dtype=np.uint8))}
        trainer.update(goal, {key: buf.sample(8, gen)["next_observations"][key]})
        version[0] += 1
