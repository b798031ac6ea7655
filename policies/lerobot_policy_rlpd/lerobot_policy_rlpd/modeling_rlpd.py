"""RLPD policy: tanh-Gaussian actor, batched critic ensemble, shared image encoder with EMA target copies.

The module holds the networks and the per-step losses; the optimisers, UTD schedule, reward relabelling and
augmentation live in the learner (`reboot_lerobot.learner.rlpd.RLPDLearner`). Actions are in env units outside
(`select_action`, replay buffers) and in [-1, 1] inside (actor output, critic input).
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from huggingface_hub import ModelCard, ModelCardData
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION
from torch import Tensor, nn

from . import losses
from .configuration_rlpd import LeRobotTrainRefused, RLPDConfig
from .encoders import ObservationEncoder
from .ensemble import CriticEnsemble

_LOG_2 = math.log(2.0)
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


class TanhGaussianActor(nn.Module):
    """MLP -> (mean, log_std), log_std clipped to [log_std_min, log_std_max]; actions tanh(N(mean, std))."""

    def __init__(
        self, in_dim: int, action_dim: int, hidden_dims: list[int], log_std_min: float, log_std_max: float
    ):
        super().__init__()
        layers: list[nn.Module] = []
        for d_in, d_out in zip([in_dim, *hidden_dims[:-1]], hidden_dims):
            layers += [nn.Linear(d_in, d_out), nn.ReLU()]
        self.trunk = nn.Sequential(*layers)
        self.mean = nn.Linear(hidden_dims[-1], action_dim)
        self.log_std = nn.Linear(hidden_dims[-1], action_dim)
        for m in self.modules():
            if isinstance(m, nn.Linear):  # RLPD's default_init: Xavier-uniform kernels, zero biases
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
        self.log_std_min, self.log_std_max = log_std_min, log_std_max

    def forward(self, z: Tensor) -> tuple[Tensor, Tensor]:
        h = self.trunk(z)
        return self.mean(h), self.log_std(h).clamp(self.log_std_min, self.log_std_max)

    def mode(self, z: Tensor) -> Tensor:
        return torch.tanh(self.forward(z)[0])

    def draw_noise(
        self, batch_shape: int | tuple[int, ...], generator: torch.Generator | None = None
    ) -> Tensor:
        """The standard-normal draw of `sample`, (*batch_shape, action_dim), apart so that a compiled step can
        take it as an input. `batch_shape` is the leading shape of the features (an int for a batch, () for
        one input)."""
        dev = self.mean.weight.device
        # drawn where the generator lives (a CUDA kernel takes only a CUDA generator), then moved to the
        # actor's
        gen_dev = generator.device if generator is not None else dev
        lead = (batch_shape,) if isinstance(batch_shape, int) else tuple(batch_shape)
        shape = (*lead, self.mean.out_features)
        return torch.randn(shape, generator=generator, device=gen_dev, dtype=self.mean.weight.dtype).to(dev)

    def sample(self, z: Tensor, generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
        """Reparameterised sample in [-1, 1] and its log-probability (tanh change of variables): features
        (..., D) give actions (..., A) and log-probabilities (...), an unbatched (D,) input an (A,) action."""
        return self.sample_with_noise(z, self.draw_noise(tuple(z.shape[:-1]), generator))

    def sample_with_noise(self, z: Tensor, eps: Tensor) -> tuple[Tensor, Tensor]:
        mean, log_std = self.forward(z)
        u = mean + log_std.exp() * eps
        log_prob = (-0.5 * eps.pow(2) - log_std - _HALF_LOG_2PI).sum(-1)
        log_prob = log_prob - (2.0 * (_LOG_2 - u - F.softplus(-2.0 * u))).sum(-1)
        return torch.tanh(u), log_prob


class RLPDPolicy(PreTrainedPolicy):
    """RLPD (Ball et al. 2023) as a LeRobot policy: `save_pretrained`/`from_pretrained`/`select_action`."""

    config_class = RLPDConfig
    name = "rlpd"

    def __init__(self, config: RLPDConfig, **kwargs: Any):
        super().__init__(config)
        config.validate_features()
        self.config = config
        a = config.action_dim
        low = torch.tensor(config.action_low if config.action_low is not None else [-1.0] * a)
        high = torch.tensor(config.action_high if config.action_high is not None else [1.0] * a)
        self.register_buffer("action_low", low.float())
        self.register_buffer("action_high", high.float())

        self.encoder = ObservationEncoder(config)
        z = self.encoder.output_dim
        self.actor = TanhGaussianActor(z, a, config.actor_hidden_dims, config.log_std_min, config.log_std_max)
        self.critic = CriticEnsemble(
            config.num_critics, z + a, config.critic_hidden_dims, config.critic_layer_norm, config.bf16_matmul
        )
        self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(math.log(config.resolved_init_temperature)))
        self.to(config.device)

    # ---- actions ------------------------------------------------------------------------------------------
    @property
    def temperature(self) -> Tensor:
        return self.log_alpha.exp()

    def to_unit_action(self, action: Tensor) -> Tensor:
        """Env units -> [-1, 1] (clipped: demonstrations may sit slightly outside the bounds)."""
        unit = 2.0 * (action - self.action_low) / (self.action_high - self.action_low) - 1.0
        return unit.clamp(-1.0, 1.0)

    def to_env_action(self, unit: Tensor) -> Tensor:
        return self.action_low + (unit + 1.0) * 0.5 * (self.action_high - self.action_low)

    # ---- networks -----------------------------------------------------------------------------------------
    def encode(self, obs: dict[str, Tensor], target: bool = False) -> Tensor:
        return (self.encoder_target if target else self.encoder)(obs)

    def q_values(
        self, z: Tensor, unit_action: Tensor, members: Tensor | None = None, target: bool = False
    ) -> Tensor:
        """(E or len(members), B) Q-values of the online or target ensemble."""
        return (self.critic_target if target else self.critic)(torch.cat([z, unit_action], dim=-1), members)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None, **kwargs: Any) -> Tensor:
        """Env-unit actions (B, A): the tanh-Gaussian mode in eval mode, a sample in train mode."""
        z = self.encoder(batch)
        if self.training:
            unit, _ = self.actor.sample(z, kwargs.get("generator"))
        else:
            unit = self.actor.mode(z)
        return self.to_env_action(unit)

    @torch.no_grad()
    def sample_action(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        """An exploration action (env units), whatever the train/eval mode."""
        unit, _ = self.actor.sample(self.encoder(batch), generator)
        return self.to_env_action(unit)

    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        return self.select_action(batch, **kwargs).unsqueeze(1)

    def reset(self) -> None:
        """Stateless between steps: nothing to clear."""

    def get_optim_params(self) -> dict[str, list[nn.Parameter]]:
        """Critic group = ensemble + shared encoder (the critic trains the encoder); actor; temperature."""
        return {
            "actor": [p for p in self.actor.parameters() if p.requires_grad],
            "critic": [p for m in (self.critic, self.encoder) for p in m.parameters() if p.requires_grad],
            "temperature": [self.log_alpha],
        }

    # ---- losses (one step each; the learner owns the schedule) ---------------------------------------------
    # One API per step, in two halves: its random draws (`draw_critic_noise`, `draw_actor_noise`: eager, on
    # the learner's generator, in the order the seeding streams fix) and its losses as a pure function of
    # tensors and those draws (`critic_loss_given_noise`, `actor_losses_given_noise`): the part `compile=True`
    # compiles whole (encoder, actor, target and ensemble in one graph, backward included), with no host
    # synchronisation.
    # Statistics come back as detached 0-dim tensors; convert them to floats only when logging.
    def draw_critic_noise(
        self, batch_size: int, generator: torch.Generator | None = None
    ) -> tuple[Tensor, Tensor]:
        """The next-action noise, then the target members: the draw order of RLPD's critic step."""
        cfg = self.config
        eps = self.actor.draw_noise(batch_size, generator)
        members = losses.sample_target_members(cfg.num_critics, cfg.num_min_qs, generator).to(eps.device)
        return eps, members

    def draw_actor_noise(self, batch_size: int, generator: torch.Generator | None = None) -> Tensor:
        """The actor step's action noise."""
        return self.actor.draw_noise(batch_size, generator)

    def critic_loss_given_noise(
        self,
        obs: dict[str, Tensor],
        unit_actions: Tensor,
        rewards: Tensor,
        masks: Tensor,
        next_obs: dict[str, Tensor],
        eps: Tensor,
        members: Tensor,
    ) -> tuple[Tensor, dict[str, Tensor]]:
        cfg = self.config
        with torch.no_grad():
            next_actions, next_log_probs = self.actor.sample_with_noise(self.encoder(next_obs), eps)
            next_qs = self.q_values(self.encoder_target(next_obs), next_actions, members, target=True)
            target = losses.td_target(
                rewards, masks, next_qs, next_log_probs, self.temperature, cfg.discount, cfg.backup_entropy,
                cfg.reward_floor, cfg.absorbing_margin, cfg.resolved_target_entropy,
            )
        qs = self.q_values(self.encoder(obs), unit_actions)
        loss = losses.critic_loss(qs, target)
        return loss, {"critic_loss": loss.detach(), "q_mean": qs.detach().mean()}

    def actor_losses_given_noise(
        self, obs: dict[str, Tensor], eps: Tensor
    ) -> tuple[Tensor, Tensor, dict[str, Tensor]]:
        """Actor loss (encoder detached) and temperature loss. The caller freezes the critic's weights
        (`critic.requires_grad_(False)`) so that no gradient is computed for them."""
        with torch.no_grad():
            z = self.encoder(obs)
        actions, log_probs = self.actor.sample_with_noise(z, eps)
        qs = self.q_values(z, actions)
        alpha = self.temperature.detach()
        a_loss = losses.actor_loss(qs, log_probs, alpha)
        t_loss = losses.temperature_loss(self.log_alpha, log_probs, self.config.resolved_target_entropy)
        info = {"actor_loss": a_loss.detach(), "temperature_loss": t_loss.detach(),
                "entropy": -log_probs.detach().mean(), "temperature": alpha}
        return a_loss, t_loss, info

    @torch.no_grad()
    def update_targets(self) -> None:
        """Polyak averaging of the target critic and target encoder (tau after every critic step)."""
        tau = self.config.tau
        for online, target in ((self.critic, self.critic_target), (self.encoder, self.encoder_target)):
            src = list(online.parameters())
            if src:
                torch._foreach_lerp_(list(target.parameters()), src, tau)

    def forward(self, batch: dict[str, Any]) -> tuple[Tensor, dict[str, float]]:
        """The TD loss of one RLPD batch (`observations`, `actions`, `rewards`, `terminated`,
        `next_observations`)."""
        # a dataset frame, e.g. from lerobot-train --resume, not a transition batch
        if "terminated" not in batch:
            raise LeRobotTrainRefused()
        masks = 1.0 - batch["terminated"].float()
        rewards = batch["rewards"].float()
        loss, info = self.critic_loss_given_noise(
            batch["observations"], self.to_unit_action(batch[ACTION + "s"]), rewards, masks,
            batch["next_observations"], *self.draw_critic_noise(rewards.shape[0]),
        )
        return loss, {k: float(v) for k, v in info.items()}

    # ---- Hub ----------------------------------------------------------------------------------------------
    def generate_model_card(self, *args: Any, **kwargs: Any) -> ModelCard:
        cfg = self.config
        card_data = ModelCardData(
            license=cfg.license or "apache-2.0",
            library_name="lerobot",
            pipeline_tag="robotics",
            tags=sorted(
                set(cfg.tags or []) | {"robotics", "lerobot", "rlpd", "reinforcement-learning", "reboot"}
            ),
            model_name="rlpd",
        )
        inputs = "\n".join(f"- `{k}`: {tuple(f.shape)}" for k, f in cfg.input_features.items())
        content = (
            f"---\n{card_data.to_yaml()}\n---\n\n# RLPD policy (reboot-lerobot)\n\n"
            "A tanh-Gaussian actor with a 10-member LayerNorm critic ensemble trained with RLPD (Ball et "
            "al., "
            "2023) as in REBOOT (Hu, Rovinsky et al., CoRL 2023).\n\n"
            f"## Inputs\n{inputs}\n\n## Action\n- `action`: ({cfg.action_dim},) in "
            f"[{cfg.action_low or -1}, {cfg.action_high or 1}]\n\n## Hyperparameters\n"
            f"critics {cfg.num_critics} (target min of {cfg.num_min_qs}), UTD {cfg.utd_ratio}, batch "
            f"{cfg.batch_size}, gamma {cfg.discount}, tau {cfg.tau}, encoder `{cfg.image_encoder}`, "
            f"entropy backup {cfg.backup_entropy}.\n\n## Use\n```python\nfrom lerobot_policy_rlpd import "
            'RLPDPolicy\npolicy = RLPDPolicy.from_pretrained("<repo_id or dir>")\n```\n'
        )
        return ModelCard(content)

    def _save_pretrained(self, save_directory: Path, state_dict: dict[str, Tensor] | None = None) -> None:
        """Weights, config, card and the processor files that stock lerobot-eval / lerobot-record load."""
        from .processor_rlpd import make_rlpd_pre_post_processors

        super()._save_pretrained(save_directory, state_dict=state_dict)
        self.generate_model_card().save(str(Path(save_directory) / "README.md"))
        for pipeline in make_rlpd_pre_post_processors(self.config):
            pipeline.save_pretrained(save_directory)

    def push_to_hub(self, repo_id: str, **kwargs: Any) -> str:
        """Push weights, config and a model card; offline it fails at once with a clear message."""
        from huggingface_hub.constants import HF_HUB_OFFLINE

        if HF_HUB_OFFLINE:
            raise RuntimeError(
                f"cannot push RLPD policy to {repo_id!r}: HF_HUB_OFFLINE=1 (offline). Keep the local copy "
                "(policy.save_pretrained(dir)) and push later with network access and a token."
            )
        return super().push_to_hub(repo_id, **kwargs)
