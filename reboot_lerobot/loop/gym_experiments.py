"""Buffer initialisation on a Gymnasium task: a prior run's replay seeds `buffer_init`'s prior buffer, against
`scratch`, seed by seed. Shared by `scripts/reproduce_sim_reposition.py` and the demo's positive control.

With `learned_prior` the prior is the harness's `prior` arm: an RLPD run from scratch on the same task (seed
`prior_seed`) whose replay dataset, rewards frozen, is loaded by `buffer_init`, which therefore comes after it
(scratch runs fill the free workers meanwhile). On Pendulum-v1 at `GymBufferInitScale`'s defaults this is a
positive control that resolves within minutes: docs/results/positive_control_pendulum.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lerobot_policy_rlpd import RLPDConfig

from reboot_lerobot.learner.gym_train import GymTrainConfig
from reboot_lerobot.learner.policy_config import PendulumControlRLPDConfig
from reboot_lerobot.learner.prior_config import PriorSourceConfig
from reboot_lerobot.loop.harness import Arm


@dataclass
class GymBufferInitScale:
    """One comparison's settings; the defaults are the Pendulum-v1 positive control."""

    env: str = "Pendulum-v1"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    steps: int = 2500  # budget of every compared run
    prior_steps: int = 3000  # the prior run's steps (= transitions in its replay)
    prior_seed: int = 100  # not a compared seed: the prior comes from another run than the ones it helps
    start_steps: int = 300
    eval_every: int = 250
    eval_episodes: int = 3
    policy: PendulumControlRLPDConfig = field(default_factory=PendulumControlRLPDConfig)


def gym_run_config(scale: GymBufferInitScale, seed: int, out: Path, steps: int, prior_root: str | None = None,
                   keep_replay: bool = False, torch_threads: int | None = 1,
                   policy: RLPDConfig | None = None) -> GymTrainConfig:
    """One `reboot-rl-gym` run of the comparison; `keep_replay` writes its replay dataset (a prior run's)."""
    return GymTrainConfig(
        env=scale.env,
        env_kwargs=dict(scale.env_kwargs),
        steps=steps,
        policy=policy or scale.policy,
        start_steps=scale.start_steps,
        eval_every=scale.eval_every,
        eval_episodes=scale.eval_episodes,
        seed=seed,
        output_dir=out,
        torch_threads=torch_threads,
        progress=False,
        prior=[PriorSourceConfig(root=prior_root, reward="frozen")] if prior_root else [],
        replay_root=out / "replay" if keep_replay else None,
    )


def gym_buffer_init_runs(
    scale: GymBufferInitScale,
    seeds: Sequence[int],
    root: Path,
    learned_prior: bool = True,
    prior_root: str | None = None,
    torch_threads: int | None = 1,
    policy: RLPDConfig | None = None,
) -> list[tuple[Arm, int]]:
    """The (arm, seed) runs for `run_arms(runs, root)`: the prior run (when `learned_prior`), then `scratch`
    and `buffer_init` for every seed. Without `learned_prior`, `prior_root` is an existing replay dataset.
    `policy` replaces the scale's RLPD config (another task's preset)."""
    if prior_root is None:
        if not learned_prior:
            raise ValueError("learned_prior=False needs prior_root: the replay dataset buffer_init loads")
        prior_root = str(Path(root) / "prior" / f"seed{scale.prior_seed}" / "replay")
    if scale.prior_seed in seeds:
        raise ValueError(f"prior_seed={scale.prior_seed} is also a compared seed; pick a seed of its own")
    def run(steps: int, prior: str | None, keep_replay: bool):
        return lambda seed, o: gym_run_config(
            scale, seed, o, steps, prior, keep_replay, torch_threads, policy
        )

    prior = Arm("prior", run(scale.prior_steps, None, True))
    scratch = Arm("scratch", run(scale.steps, None, False))
    buffer_init = Arm(
        "buffer_init", run(scale.steps, prior_root, False), after="prior" if learned_prior else None
    )
    runs = [(prior, scale.prior_seed)] if learned_prior else []
    return runs + sorted(
        [(a, s) for a in (scratch, buffer_init) for s in seeds], key=lambda r: (r[1], r[0].name)
    )
