"""The sim experiments' scale presets and the in-hand run config they give.

`SimScale` holds the knobs every sim experiment shares (camera size, episode length, warm-up, evaluation
cadence, the RLPD settings, how many runs at once); `ExperimentScale` is the in-hand experiment scripts'
preset. `sim_train_config` turns a scale, a task and a seed into one `reboot-train` config for the harness
(`reboot_lerobot.loop.harness`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from reboot_lerobot.learner.policy_config import (
    FastSimExperimentRLPDConfig,
    SimExperimentRLPDConfig,
    plain_rlpd_config,
)
from reboot_lerobot.loop.config import PriorSourceConfig, RebootTrainConfig


@dataclass
class SimScale:
    """The knobs the sim experiments share; the CPU defaults are small, `pixels=True` is the GPU setting."""

    image_size: int = 64
    episode_steps: int = 40
    start_steps: int = 500
    eval_every: int = 500
    eval_episodes: int = 10
    pixels: bool = False  # both cameras + VICE rewards (GPU); False: object state + ground-truth reward (CPU)
    goals_root: str = "outputs/goals"  # pixel runs: <goals_root>/<task> from reboot-collect-goals
    # relative control: each action moves every finger joint at most this far (rad) from where it is
    # (`--learner.joint_step_rad`); None: absolute joint targets
    joint_step_rad: float | None = None
    # Every run's RLPD config (--scale.policy.batch_size, --scale.policy.device=cuda,
    # --scale.policy.compile=true, --scale.policy.bf16_matmul=true: with compile the fastest CPU setting,
    # docs/rlpd.md); initial temperature 0.01 (`SimExperimentRLPDConfig`). `image_encoder` follows `pixels`
    # (MobileNetV3 on pixels, as the paper).
    policy: SimExperimentRLPDConfig = field(default_factory=SimExperimentRLPDConfig)
    # runs at once, each in its own process with cores / jobs torch threads; 0: the faster of one run with
    # every core and one 1-thread run per core on this machine, by its record or a measurement
    # (`reboot_lerobot.loop.schedule`); -1: measure afresh
    jobs: int = 0
    # A Ray cluster to run on ("auto" on one of its nodes, or "ray://<head>:10001"); None starts a local Ray
    # on this machine's cores.
    ray_address: str | None = None


@dataclass
class ExperimentScale(SimScale):
    """The in-hand experiment scripts' scale: 20 evaluation starts every 1000 steps (the success rate moves in
    steps of 0.05) and the fastest learner. A subclass, not a default factory, because draccus rebuilds a
    nested config from its class defaults once any of its flags is given (`--scale.jobs=1` would otherwise
    reset the rest)."""

    eval_every: int = 1000
    eval_episodes: int = 20
    policy: FastSimExperimentRLPDConfig = field(default_factory=FastSimExperimentRLPDConfig)


def sim_train_config(scale: SimScale, task: str, out: Path, seed: int, steps: int,
                     prior: Sequence[PriorSourceConfig] = (), fine_tune_from: str | None = None,
                     freeze_at_end: bool = True) -> RebootTrainConfig:
    """A `reboot-train` config on the sim twin with oracle resets (the in-hand learner alone)."""
    from reboot_lerobot.loop.config import LearnerConfig, ResetConfig, RewardConfig
    from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig
    from reboot_lerobot.tasks import TASK_OBJECT

    reward = (RewardConfig(type="vice", goal_root=str(Path(scale.goals_root) / task)) if scale.pixels
              else RewardConfig(type="ground_truth"))
    learner = LearnerConfig(use_images=scale.pixels, use_object_state=not scale.pixels,
                            fine_tune_from=fine_tune_from, joint_step_rad=scale.joint_step_rad)
    policy = plain_rlpd_config(scale.policy, image_encoder="mobilenet_v3_small" if scale.pixels else "drq")
    return RebootTrainConfig(
        task=task, robot=RebootHandSimConfig(object=TASK_OBJECT[task], image_size=scale.image_size),
        output_dir=str(out), prior=list(prior), reward=reward, reset=ResetConfig(mode="oracle"),
        learner=learner, policy=policy,
        total_env_steps=steps, episode_steps=scale.episode_steps, start_steps=scale.start_steps,
        eval_every=scale.eval_every, eval_episodes=scale.eval_episodes, seed=seed,
        freeze_at_end=freeze_at_end)
