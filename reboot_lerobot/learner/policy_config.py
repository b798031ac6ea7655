"""RLPD config presets for the CPU experiments, and the plain `RLPDConfig` a policy is built from.

draccus rebuilds a nested config from its class defaults as soon as one of its flags is given, so a preset
that only changed a default factory (`RLPDConfig(init_temperature=0.01)`) would lose its values on
`--policy.compile=true`. A preset is therefore a subclass that changes class defaults; `plain_rlpd_config`
turns it back into the registered `RLPDConfig` (type `rlpd`) before a policy is built and saved.
"""

from __future__ import annotations

import dataclasses

from lerobot_policy_rlpd import RLPDConfig


@dataclasses.dataclass
class SimExperimentRLPDConfig(RLPDConfig):
    """RLPD for the state-based sim experiments: the initial SAC temperature is 0.01, not RLPD's 1.0. Their
    ground-truth rewards are about -0.5 per step, so at 1.0 the entropy bonus of a 16-19-D action outweighs
    them for thousands of updates and the hand barely moves the object."""

    init_temperature: float | None = 0.01


@dataclasses.dataclass
class FastSimExperimentRLPDConfig(SimExperimentRLPDConfig):
    """The in-hand experiment scripts' learner: `SimExperimentRLPDConfig` at this CPU's fastest measured
    setting, `torch.compile` (same float32 results within rounding) + bfloat16 matmuls (docs/rlpd.md; the
    learning checks behind it: docs/results/check_numerics_*).
    `--scale.policy.compile=false --scale.policy.bf16_matmul=false` is float32 eager."""

    compile: bool = True
    bf16_matmul: bool = True


def plain_rlpd_config(cfg: RLPDConfig, **changes) -> RLPDConfig:
    """`cfg`'s values (any preset subclass) as a plain `RLPDConfig`, with `changes` applied."""
    values = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(RLPDConfig) if f.init}
    return RLPDConfig(**{**values, **changes})


@dataclasses.dataclass
class PendulumControlRLPDConfig(RLPDConfig):
    """RLPD sized for Pendulum-v1's positive control of buffer initialisation (a 3-D observation, 1-D action):
    64-64 networks, batch 128, UTD 2 and RLPD's own initial temperature (Pendulum's rewards are of order 1-10, so
    the sim experiments' 0.01 is not needed). At this size one run takes about half a minute on one CPU core."""  # noqa: E501

    utd_ratio: int = 2
    batch_size: int = 128
    actor_hidden_dims: list[int] = dataclasses.field(default_factory=lambda: [64, 64])
    critic_hidden_dims: list[int] = dataclasses.field(default_factory=lambda: [64, 64])
