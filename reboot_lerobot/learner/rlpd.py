"""The RLPD update: UTD critic steps on sub-batches, then one actor and one temperature step.

Per `update(batch)` (a batch of `utd_ratio * batch_size` rows, as `MixedSampler.sample` returns): rows flagged
`relabel` get their reward from the live reward function (computed on their next observations, VICE's
log p(goal | o')), images get DrQ random shifts (obs and next obs independently), and terminal masks come from
`terminated` only (a time-limit truncation still bootstraps). Each critic step draws its own 2-of-10 target
members and is followed by a Polyak update of the target critic and target encoder.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy
from lerobot_policy_rlpd.encoders import random_shift, to_float_image

from reboot_lerobot.learner.relabel_cache import FrameRewardCache
from reboot_lerobot.seeding import restore_generator, torch_generator

RewardFn = Callable[[dict[str, np.ndarray]], np.ndarray]
# One fused kernel per step instead of a dozen foreach passes (supported on CPU and CUDA).
_ADAM = {"fused": True}


def relabel_rewards(batch: dict[str, Any], reward_fn: RewardFn | None) -> dict[str, Any]:
    """Replace the rewards of `relabel` rows by reward_fn(their next observations); other rows keep theirs."""
    mask = batch["relabel"]
    if reward_fn is None or not bool(mask.any()):
        return batch
    idx = mask.nonzero(as_tuple=True)[0]
    if isinstance(reward_fn, FrameRewardCache):
        new = reward_fn.rewards_of_rows(batch, idx.numpy())
    else:
        next_obs = {k: v[idx].numpy() for k, v in batch["next_observations"].items()}
        new = np.asarray(reward_fn(next_obs), dtype=np.float32).reshape(-1)
    if new.shape[0] != idx.shape[0]:
        raise ValueError(f"reward_fn returned {new.shape[0]} rewards for {idx.shape[0]} observations")
    rewards = batch["rewards"].clone()
    rewards[idx] = torch.from_numpy(new)
    return {**batch, "rewards": rewards}


class RLPDLearner:
    """Owns the three Adam optimisers and runs RLPD updates on a `RLPDPolicy`.

    `cfg` (optional) replaces the policy's update hyperparameters (it must describe the same networks);
    `reward_fn(obs_batch) -> (N,)` relabels rows whose `relabel` flag is set.
    """

    def __init__(
        self,
        policy: RLPDPolicy,
        cfg: RLPDConfig | None = None,
        reward_fn: RewardFn | None = None,
        seed: int | None = None,
    ):
        if cfg is not None and cfg is not policy.config:
            for name in (
                "input_features",
                "output_features",
                "num_critics",
                "critic_hidden_dims",
                "image_encoder",
            ):
                if getattr(cfg, name) != getattr(policy.config, name):
                    raise ValueError(f"cfg.{name} differs from the policy's; build the policy from this cfg")
            policy.config = cfg
        self.policy = policy
        self.cfg = policy.config
        self.reward_fn = reward_fn
        self.device = torch.device(self.cfg.device or "cpu")
        # Two streams on the policy's device: the losses' draws (actor noise, target members) and DrQ's
        # shifts.
        self.generator = torch_generator(seed, "learner", self.device)
        self.augment_generator = torch_generator(seed, "drq", self.device)
        groups = policy.get_optim_params()
        self.optimizers = {
            "actor": torch.optim.Adam(groups["actor"], lr=self.cfg.actor_lr, **_ADAM),
            "critic": torch.optim.Adam(groups["critic"], lr=self.cfg.critic_lr, **_ADAM),
            "temperature": torch.optim.Adam(groups["temperature"], lr=self.cfg.temperature_lr),
        }
        self.num_updates = 0
        # compile=True: each step's losses (encoder, actor, target, ensemble; forward and backward) as one
        # graph
        self._critic_losses = policy.critic_loss_given_noise
        self._actor_losses = policy.actor_losses_given_noise
        if self.cfg.compile:
            # fullgraph: a graph break raises here instead of silently running part of the step eagerly
            self._critic_losses = torch.compile(self._critic_losses, dynamic=False, fullgraph=True)
            self._actor_losses = torch.compile(self._actor_losses, dynamic=False, fullgraph=True)

    # ---- batch preparation ---------------------------------------------------------------------------------
    def _augment(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        pad = self.cfg.drq_pad
        keys = set(self.cfg.image_keys)
        # shift on uint8, then scale to [0, 1] once for all the encoder passes of this update
        return {k: to_float_image(random_shift(v, pad, self.augment_generator)) if k in keys else v
                for k, v in obs.items()}

    def prepare(self, batch: dict[str, Any]) -> dict[str, Any]:
        """Relabel, move to the device, scale actions to [-1, 1], build masks, augment images."""
        batch = relabel_rewards(batch, self.reward_fn)
        dev = self.device
        obs = {k: v.to(dev, non_blocking=True) for k, v in batch["observations"].items()}
        next_obs = {k: v.to(dev, non_blocking=True) for k, v in batch["next_observations"].items()}
        return {
            "observations": self._augment(obs),
            "next_observations": self._augment(next_obs),
            "actions": self.policy.to_unit_action(batch["actions"].to(dev).float()),
            "rewards": batch["rewards"].to(dev).float(),
            "masks": 1.0 - batch["terminated"].to(dev).float(),  # truncation is not termination
        }

    # ---- update --------------------------------------------------------------------------------------------
    def critic_step(self, mb: dict[str, Any]) -> dict[str, torch.Tensor]:
        eps, members = self.policy.draw_critic_noise(int(mb["rewards"].shape[0]), self.generator)
        loss, info = self._critic_losses(
            mb["observations"],
            mb["actions"],
            mb["rewards"],
            mb["masks"],
            mb["next_observations"],
            eps,
            members,
        )
        opt = self.optimizers["critic"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        self.policy.update_targets()
        return info

    def actor_step(self, mb: dict[str, Any]) -> dict[str, torch.Tensor]:
        """The actor and temperature losses share one backward: the actor loss reads alpha detached and the
        temperature loss reads log-probabilities detached, so each gets exactly its own gradient."""
        policy = self.policy
        eps = policy.draw_actor_noise(int(mb["rewards"].shape[0]), self.generator)
        policy.critic.requires_grad_(False)  # the actor step does not differentiate the critic's weights
        try:
            a_loss, t_loss, info = self._actor_losses(mb["observations"], eps)
        finally:
            policy.critic.requires_grad_(True)
        actor_opt, temp_opt = self.optimizers["actor"], self.optimizers["temperature"]
        actor_opt.zero_grad(set_to_none=True)
        temp_opt.zero_grad(set_to_none=True)
        (a_loss + t_loss).backward()
        actor_opt.step()
        temp_opt.step()
        return info

    def update(self, batch: dict[str, Any]) -> dict[str, float]:
        """One RLPD update on `utd_ratio * B` rows: UTD critic steps on consecutive slices, then the actor and
        temperature on the last slice. A batch with `is_prior` must be mixed in every slice
        (`MixedSampler.sample(n, minibatches=utd_ratio)`). Returns the last critic step's and the actor step's
        statistics."""
        n = int(batch["rewards"].shape[0])
        utd = self.cfg.utd_ratio
        if n % utd:
            raise ValueError(f"batch of {n} rows does not split into utd_ratio={utd} equal critic batches")
        if "is_prior" in batch:
            check_minibatch_mix(batch["is_prior"], utd)
        self.policy.train()
        data = self.prepare(batch)
        size = n // utd
        stats: dict[str, torch.Tensor] = {}
        for i in range(utd):
            mb = _slice(data, i * size, (i + 1) * size)
            stats.update(self.critic_step(mb))
        stats.update(self.actor_step(mb))
        self.num_updates += 1
        return to_floats(stats)

    def state_dict(self) -> dict[str, Any]:
        """Optimiser states, the update count and the learner's RNG (the networks are in the policy)."""
        state: dict[str, Any] = {"optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
                                 "num_updates": self.num_updates}
        state["generator"] = self.generator.get_state()
        state["augment_generator"] = self.augment_generator.get_state()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for k, o in self.optimizers.items():
            o.load_state_dict(state["optimizers"][k])
        self.num_updates = int(state["num_updates"])
        for name, stream in (("generator", "learner"), ("augment_generator", "drq")):
            restore_generator(getattr(self, name), state.get(name), stream)


def check_minibatch_mix(is_prior: torch.Tensor, minibatches: int) -> None:
    """Refuse a draw whose UTD slices are not each mixed like the whole (RLPD's symmetric sampling)."""
    per_slice = is_prior.reshape(minibatches, -1).sum(dim=1)
    share = int(is_prior.sum()) / minibatches
    if bool(((per_slice - share).abs() > 1).any()):
        raise ValueError(
            f"prior rows per critic minibatch are {per_slice.tolist()}, not {share:g} each: draw batches "
            "with "
            f"MixedSampler.sample(n, minibatches=utd_ratio) so every minibatch is half prior, half online"
        )


def to_floats(stats: dict[str, torch.Tensor]) -> dict[str, float]:
    """0-dim statistics tensors -> floats in one device-to-host copy (one synchronisation per update)."""
    values = torch.stack([v.detach().float() for v in stats.values()]).tolist()
    return dict(zip(stats, values))


def _slice(data: dict[str, Any], lo: int, hi: int) -> dict[str, Any]:
    return {
        k: ({kk: vv[lo:hi] for kk, vv in v.items()} if isinstance(v, dict) else v[lo:hi])
        for k, v in data.items()
    }
