"""How the learner uses prior data, at the granularity it acts on: every critic minibatch and the actor's
minibatch of an update is half prior, half online (RLPD's interleaved symmetric sampling), a drop is valued
below holding the object, and every random stream is seeded apart from the others on the device it draws
on."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy, losses

from reboot_lerobot.learner.buffer import MixedSampler, ReplayBuffer, symmetric_layout
from reboot_lerobot.learner.rlpd import RLPDLearner
from reboot_lerobot.loop.reward_source import GROUND_TRUTH_HELD_FLOOR, GroundTruthReward
from reboot_lerobot.seeding import stream_seed, torch_generator

STATE = "observation.state"
SPEC = {STATE: ((5,), np.dtype(np.float32))}
PRIOR_MARK = 500.0  # prior rows carry state[0] >= 500, online rows < 500


def _cfg(**kw) -> RLPDConfig:
    base = dict(
        input_features={STATE: PolicyFeature(type=FeatureType.STATE, shape=(5,))},
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(3,))},
        actor_hidden_dims=[16, 16], critic_hidden_dims=[16, 16], num_critics=4, batch_size=8, utd_ratio=4,
    )
    base.update(kw)
    return RLPDConfig(**base)


def _filled(offset: float, n: int = 40) -> ReplayBuffer:
    buf = ReplayBuffer(100, SPEC, action_dim=3)
    for t in range(n):
        obs = {STATE: np.full(5, offset + t, np.float32)}
        nxt = {STATE: np.full(5, offset + t + 1, np.float32)}
        buf.add_transition(obs, np.zeros(3), -1.0, nxt, terminated=False, truncated=t == n - 1)
    return buf


@pytest.mark.parametrize("batch_size,utd,fraction", [(256, 4, 0.5), (7, 4, 0.5), (5, 3, 0.5), (9, 4, 0.25),
                                                     (8, 1, 0.5), (6, 2, 1.0), (6, 2, 0.0)])
def test_every_minibatch_of_a_draw_holds_its_share_of_prior_rows(batch_size, utd, fraction):
    online, prior = _filled(0.0), _filled(PRIOR_MARK)
    sampler = MixedSampler(online, prior, prior_fraction=fraction)
    batch = sampler.sample(batch_size * utd, np.random.default_rng(0), minibatches=utd)
    from_prior = batch["observations"][STATE][:, 0] >= PRIOR_MARK
    assert torch.equal(batch["is_prior"], from_prior)  # the flag says where each row came from
    per_slice = from_prior.reshape(utd, batch_size).sum(dim=1).numpy()
    share = batch_size * fraction
    assert np.all(np.abs(per_slice - share) < 1.0), per_slice  # each minibatch within one row of its share
    assert per_slice.sum() == math.floor(batch_size * utd * fraction + 0.5)  # the whole draw exact
    if 0 < fraction < 1 and batch_size >= 4:
        # interleaved, as RLPD's combine: no minibatch has its prior rows bunched at one end
        first_half = from_prior.reshape(utd, batch_size)[:, : batch_size // 2].sum(dim=1).numpy()
        assert np.all(first_half >= 1)


def test_layout_rejects_a_draw_that_does_not_split():
    with pytest.raises(ValueError, match="minibatches=4"):
        symmetric_layout(30, 4, 0.5)


def test_each_critic_step_and_the_actor_see_half_prior_rows():
    """The defect this replaces: prior rows first, contiguous UTD slices -> 100 %, 100 %, 0 %, 0 % prior."""
    policy = RLPDPolicy(_cfg())
    learner = RLPDLearner(policy, seed=0)
    sampler = MixedSampler(_filled(0.0), _filled(PRIOR_MARK))
    seen: list[tuple[str, int, int]] = []
    critic_step, actor_step = learner.critic_step, learner.actor_step

    slices: list[torch.Tensor] = []

    def spy(name, step):
        def wrapped(mb):
            rows = mb["observations"][STATE][:, 0]
            seen.append((name, int((rows >= PRIOR_MARK).sum()), int(rows.shape[0])))
            slices.append(rows.clone())
            return step(mb)
        return wrapped

    learner.critic_step, learner.actor_step = spy("critic", critic_step), spy("actor", actor_step)
    learner.update(sampler.sample(32, np.random.default_rng(1), minibatches=4))
    assert seen == [("critic", 4, 8)] * 4 + [("actor", 4, 8)]
    assert torch.equal(slices[-1], slices[-2])  # the actor trains on the last critic minibatch, as RLPD
    assert len({tuple(x.tolist()) for x in slices[:4]}) == 4  # four different critic minibatches


def test_learner_refuses_a_draw_whose_minibatches_are_not_mixed():
    learner = RLPDLearner(RLPDPolicy(_cfg()), seed=0)
    batch = MixedSampler(_filled(0.0), _filled(PRIOR_MARK)).sample(
        32, np.random.default_rng(1), minibatches=4
    )
    order = torch.argsort(~batch["is_prior"], stable=True)  # the old layout: every prior row first
    batch = {
        k: ({kk: vv[order] for kk, vv in v.items()} if isinstance(v, dict) else v[order])
        for k, v in batch.items()
    }
    with pytest.raises(ValueError, match=r"minibatches=utd_ratio"):
        learner.update(batch)


# ---- drops -------------------------------------------------------------------------------------------------
FLOOR = GroundTruthReward.reward_floor  # -pi: the worst ground-truth reward of an object still in the hand


@pytest.mark.parametrize("backup_entropy,alpha", [(False, 0.0), (True, 1.0), (True, 0.05)])
def test_drop_target_is_below_holding_at_the_worst_angle_for_ever(backup_entropy, alpha):
    gamma, target_entropy = 0.99, -8.0  # 16 joints: RLPD's -|A|/2
    assert FLOOR == GROUND_TRUTH_HELD_FLOOR == -math.pi
    # holding at the worst angle for ever, the policy at its target entropy: the soft return of carrying on
    worst_hold = (FLOOR + (alpha * target_entropy if backup_entropy else 0.0)) / (1 - gamma)
    next_q = torch.full((2, 3), worst_hold)  # two target members, three rows
    log_probs = torch.full((3,), -target_entropy)  # -log pi = target entropy
    # holding at the worst angle; a drop near the goal; a bad row
    rewards = torch.tensor([FLOOR, -0.1 - 10.0, -20.0])
    masks = torch.tensor([1.0, 0.0, 1.0])
    t = losses.td_target(
        rewards, masks, next_q, log_probs, alpha, gamma, backup_entropy, FLOOR, 1.0, target_entropy
    )
    soft_next = worst_hold - (alpha * log_probs[0] if backup_entropy else 0.0)
    # a non-terminal row: RLPD
    assert float(t[0]) == pytest.approx(float(FLOOR + gamma * soft_next), rel=1e-5)
    assert t[1] < worst_hold  # dropping is worse than the worst way of holding on
    assert torch.isclose(t[2], t[0])  # a non-terminal reward below the floor counts as the floor
    rlpd = losses.td_target(rewards, masks, next_q, log_probs, alpha, gamma, backup_entropy)
    assert rlpd[1] > worst_hold  # RLPD's zero bootstrap: the defect (a drop worth -10 once)


@pytest.mark.parametrize("floor,drop_below_hold", [(FLOOR, True), (None, False)])
def test_critic_learns_dropping_is_worse_than_holding(floor, drop_below_hold):
    """One state, two actions: hold (reward -2 for ever, value -20 at gamma 0.9) or drop (-12, terminal).
    With the absorbing drop the trained critic ranks holding above dropping; with RLPD's zero bootstrap it
    does not."""
    torch.manual_seed(0)
    policy = RLPDPolicy(_cfg(num_critics=2, utd_ratio=1, batch_size=64, critic_hidden_dims=[32, 32],
                             reward_floor=floor, init_temperature=1e-4, critic_lr=3e-3, discount=0.9,
                             tau=0.05))
    learner = RLPDLearner(policy, seed=0)
    s = torch.zeros(64, 5)
    hold, drop = torch.tensor([1.0, 1.0, 1.0]), torch.tensor([-1.0, -1.0, -1.0])
    is_drop = torch.arange(64) % 2 == 1
    data = {"observations": {STATE: s}, "next_observations": {STATE: s},
            "actions": torch.where(is_drop[:, None], drop, hold),
            "rewards": torch.where(is_drop, -12.0, -2.0), "masks": (~is_drop).float()}
    for _ in range(1500):
        learner.critic_step(data)
    with torch.no_grad():
        q = policy.q_values(s[:2], torch.stack([hold, drop])).mean(dim=0)
    assert bool(q[1] < q[0]) is drop_below_hold, q


def test_the_loop_gives_the_policy_its_reward_floor(tmp_path):
    from reboot_lerobot.loop.autonomous import RebootTrainer
    from reboot_lerobot.loop.config import LearnerConfig, RebootTrainConfig, ResetConfig, RewardConfig
    from reboot_lerobot.loop.policy_setup import build_policy
    from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig

    def cfg(out, fine_tune_from=None, **policy):
        return RebootTrainConfig(task="three_prong_pose_a", robot=RebootHandSimConfig(image_size=32),
                                 output_dir=str(out), reward=RewardConfig(type="ground_truth"),
                                 reset=ResetConfig(mode="oracle"), total_env_steps=20, episode_steps=10,
                                 learner=LearnerConfig(use_images=False, use_object_state=True,
                                                       fine_tune_from=fine_tune_from),
                                 policy=RLPDConfig(push_to_hub=False, **policy))

    trainer = RebootTrainer(cfg(tmp_path / "a", utd_ratio=2, batch_size=16))
    assert trainer.policy.config.reward_floor == -math.pi and trainer.policy.config.backup_entropy
    trainer.policy.save_pretrained(tmp_path / "pretrained")
    # fine-tuning keeps the networks but takes this run's update settings (UTD, batch, floor)
    run = cfg(tmp_path / "b", utd_ratio=4, batch_size=8, fine_tune_from=str(tmp_path / "pretrained"))
    tuned = build_policy(run.policy, run.learner, run.reward.type, 32, reward_floor=-10.0)
    assert (tuned.config.utd_ratio, tuned.config.batch_size, tuned.config.reward_floor) == (4, 8, -10.0)
    vice = RewardConfig(goal_root=str(tmp_path))
    assert vice.vice_reward_floor == -10.0
    with pytest.raises(ValueError, match="vice_reward_floor"):
        RewardConfig(type="vice", goal_root="x", vice_reward_floor=0.5)


# ---- random streams ----------------------------------------------------------------------------------------
def test_streams_are_derived_from_the_seed_and_independent():
    assert stream_seed(3, "learner") == stream_seed(3, "learner")
    seeds = {stream_seed(3, s) for s in ("exploration", "learner", "drq", "vice")}
    assert len(seeds) == 4 and stream_seed(4, "learner") not in seeds
    a, b = torch_generator(3, "learner"), torch_generator(3, "drq")
    assert not torch.equal(torch.rand(8, generator=a), torch.rand(8, generator=b))


def test_learner_generators_live_on_the_policy_device_and_resume():
    learner = RLPDLearner(RLPDPolicy(_cfg(utd_ratio=1)), seed=5)
    assert learner.generator.device == learner.device == learner.augment_generator.device
    state = learner.state_dict()
    x = torch.rand(4, generator=learner.generator), torch.rand(4, generator=learner.augment_generator)
    other = RLPDLearner(RLPDPolicy(_cfg(utd_ratio=1)), seed=99)
    other.load_state_dict(state)
    y = torch.rand(4, generator=other.generator), torch.rand(4, generator=other.augment_generator)
    assert torch.equal(x[0], y[0]) and torch.equal(x[1], y[1])
