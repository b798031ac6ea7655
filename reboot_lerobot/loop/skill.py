"""The skill experiments' protocol: an episode length per task chosen from what the hand can do, evaluation on
50 starts of the training start distribution, and the trivial baselines every curve is read against.

Why: with the earlier 40-step episodes no controller could turn the valve far enough (0.8 success needed 45-50
degrees per episode; the scripted gait turned 17), and 20 evaluation starts moved success in steps of 0.05, so
every committed curve measured what uniformly random finger targets already score. The horizons below come
from `scripts/measure_skill_solvability.py` (docs/results/skill_solvability): the lookahead controller's
success on the evaluation starts reaches >= 0.9 within them.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

from reboot_lerobot.loop.scales import ExperimentScale, SimScale

logger = logging.getLogger(__name__)

# Episode length (10 Hz steps) per task; see the module docstring and
# docs/results/skill_solvability/README.md. Lookahead controller at these lengths (success on the evaluation
# starts): Pose A 0.94, Pose B 1.00, football 0.93, T-pipe 0.85 (not yet 0.9; the paper's T-pipe level is
# 0.6). Both poses share one length: one's replay is the other's prior.
SKILL_EPISODE_STEPS: dict[str, int] = {
    "three_prong_pose_a": 150,
    "three_prong_pose_b": 150,
    "t_pipe": 600,
    "football": 50,
}
SKILL_EVAL_EPISODES = 50  # success in steps of 0.02, a 95 % interval of about +-0.11 at 0.8


@dataclass
class SkillScale(ExperimentScale):
    """ExperimentScale with the skill protocol: the task's measured horizon, 50 evaluation starts every 5000
    steps. `--scale.episode_steps=N` overrides the horizon (0: the task's)."""

    episode_steps: int = 0
    eval_every: int = 5000
    eval_episodes: int = SKILL_EVAL_EPISODES
    # measured: the learner's numerics (compile, bf16 matmuls) are the fastest measured on this machine kind
    # (`loop/numerics.py`); as_set: --scale.policy.compile / --scale.policy.bf16_matmul as given
    numerics: str = "measured"

    def __post_init__(self) -> None:
        parent_check = getattr(super(), "__post_init__", None)
        if parent_check is not None:
            parent_check()
        if self.numerics not in ("measured", "as_set"):
            raise ValueError(
                f"numerics={self.numerics!r}: choose measured (fastest on this machine) or as_set"
            )
        if self.eval_episodes < 1 or self.eval_every < 1:
            raise ValueError(
                f"eval_episodes={self.eval_episodes}, eval_every={self.eval_every}: both must be >= 1"
            )
        if self.episode_steps < 0:
            raise ValueError(
                f"episode_steps={self.episode_steps}: give a positive length, or 0 for the task's"
            )


def scale_for_task(scale: SimScale, task: str) -> SimScale:
    """`scale` with the task's measured episode length where it asks for it (episode_steps 0) and, for a
    SkillScale with numerics=measured, this machine's fastest learner numerics."""
    if task not in SKILL_EPISODE_STEPS:
        raise ValueError(f"task={task!r}: choose one of {tuple(SKILL_EPISODE_STEPS)}")
    scale = replace(scale, episode_steps=scale.episode_steps or SKILL_EPISODE_STEPS[task])
    cpu_state_run = not scale.pixels and str(getattr(scale.policy, "device", "cpu")).startswith("cpu")
    if getattr(scale, "numerics", "as_set") == "measured" and cpu_state_run:
        from reboot_lerobot.loop.numerics import choose_numerics

        chosen = choose_numerics()
        if (scale.policy.compile, scale.policy.bf16_matmul) != (chosen.compile, chosen.bf16_matmul):
            logger.info(
                "numerics=measured: compile=%s bf16_matmul=%s instead of %s/%s (pass "
                "--scale.numerics=as_set to keep the policy's flags)",
                chosen.compile,
                chosen.bf16_matmul,
                scale.policy.compile,
                scale.policy.bf16_matmul,
            )
        scale = replace(
            scale, policy=replace(scale.policy, compile=chosen.compile, bf16_matmul=chosen.bf16_matmul)
        )
    return scale
