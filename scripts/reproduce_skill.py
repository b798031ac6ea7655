#!/usr/bin/env python
"""Does RLPD learn the in-hand skill from scratch? One task, several seeds, the skill protocol (issue 31).

    python scripts/reproduce_skill.py                               # 3-prong Pose A, 3 seeds, 100k steps each
    python scripts/reproduce_skill.py --task=football --seeds='[0,1,2,3,4]' --steps=60000
    python scripts/reproduce_skill.py --arms='[expert_prior]' \
        --expert_prior_steps=7500   # the learner's control

Each seed trains `task` from scratch (state + ground-truth reward, oracle resets, the paper's learner: UTD 4,
REDQ 10/2, batch 256) with the task's measured episode length and 50 evaluation starts every 5000 steps
(`reboot_lerobot.loop.skill`). Runs resume when the command is rerun (checkpoint + replay on disk), so a long
experiment is run on a fixed commit in a git worktree and rerun after any stop. Writes <output_dir>/report/
(success rate vs environment steps and wall-clock, threshold 0.8, the hold and random baselines measured on
the same starts and horizon drawn on the curves), results.json with `metric: success_rate`, and
baselines.json.

The `expert_prior` arm is the learner's positive control: the same runs with `expert_prior_steps` transitions
of the lookahead controller (`sim/lookahead.py`, 0.94 success on Pose A) in the prior buffer (50/50 batches,
the task's own reward). If scratch stalls and this arm learns, the learner and its inputs can learn the task
and exploration is what scratch lacks; if this arm stalls too, look at the learner, its inputs or the reward.
"""

import json
from dataclasses import dataclass, field
from pathlib import Path

import draccus

import reboot_lerobot  # noqa: F401
from reboot_lerobot.loop.config import PriorSourceConfig
from reboot_lerobot.loop.harness import Arm, grid, run_arms
from reboot_lerobot.loop.report import write_report
from reboot_lerobot.loop.scales import sim_train_config
from reboot_lerobot.loop.scripted_prior import lookahead_prior_replay
from reboot_lerobot.loop.skill import SkillScale, scale_for_task
from reboot_lerobot.sim.horizon import baseline_success
from reboot_lerobot.tasks import TASKS

ARMS = ("scratch", "expert_prior")


@dataclass
class SkillConfig:
    output_dir: str = "outputs/reproduce/skill_three_prong_pose_a"
    task: str = "three_prong_pose_a"
    scale: SkillScale = field(default_factory=SkillScale)
    steps: int = 100_000  # environment steps per run (the budget for 0.8 success)
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    threshold: float = 0.8  # success rate
    # scratch (the runs) and/or expert_prior (the learner's positive control, see the docstring)
    arms: list[str] = field(default_factory=lambda: ["scratch"])
    expert_prior_steps: int = 7500  # lookahead-controller transitions recorded once for the expert_prior arm

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"task={self.task!r}: choose one of {TASKS}")
        if not self.seeds:
            raise ValueError("seeds is empty: give at least one, e.g. --seeds='[0,1,2]'")
        if self.steps < 1:
            raise ValueError(f"steps={self.steps} is invalid: it must be >= 1 (environment steps per run)")
        if not 0.0 < self.threshold <= 1.0:
            raise ValueError(f"threshold={self.threshold} is a success rate: choose it in (0, 1]")
        unknown = set(self.arms) - set(ARMS)
        if unknown or not self.arms:
            raise ValueError(f"arms={self.arms}: choose from {ARMS}")
        if "expert_prior" in self.arms and self.expert_prior_steps < 1:
            raise ValueError(f"expert_prior_steps={self.expert_prior_steps}: the expert_prior arm needs >= 1")


@draccus.wrap()
def main(cfg: SkillConfig) -> None:
    out = Path(cfg.output_dir)
    scale = scale_for_task(cfg.scale, cfg.task)
    baselines_json = out / "baselines.json"
    key = {"task": cfg.task, "episode_steps": scale.episode_steps, "episodes": scale.eval_episodes,
           "joint_step_rad": scale.joint_step_rad}  # None (absolute targets) matches files written before it
    cached = json.loads(baselines_json.read_text()) if baselines_json.exists() else {}
    if {k: cached.get(k) for k in key} == key:
        baselines = cached["success_rate"]
    else:  # hold and random on the evaluation starts, at this horizon: a minute, once per protocol
        baselines = baseline_success(cfg.task, scale.episode_steps, scale.eval_episodes, scale.joint_step_rad)
        out.mkdir(parents=True, exist_ok=True)
        baselines_json.write_text(json.dumps({**key, "success_rate": baselines}, indent=2))
    print(
        json.dumps({"task": cfg.task, "episode_steps": scale.episode_steps, "baselines": baselines}),
        flush=True,
    )
    arms = []
    if "scratch" in cfg.arms:
        arms.append(Arm("scratch", lambda seed, o: sim_train_config(scale, cfg.task, o, seed, cfg.steps)))
    if "expert_prior" in cfg.arms:
        replay = lookahead_prior_replay(scale, cfg.task, out / "expert" / "lookahead", cfg.expert_prior_steps)
        prior = [PriorSourceConfig(root=replay, reward="relabel")]
        arms.append(Arm("expert_prior", lambda seed, o: sim_train_config(scale, cfg.task, o, seed, cfg.steps,
                                                                          prior=prior)))
    results = run_arms(grid(arms, cfg.seeds), out / "runs", jobs=scale.jobs, ray_address=scale.ray_address)
    title = (
        f"{cfg.task} from scratch, {scale.episode_steps}-step episodes, {scale.eval_episodes} evaluation "
        "starts"
    )
    report = write_report(results, out / "report", cfg.threshold, title, [], cfg.steps, baselines=baselines)
    print(json.dumps({"arms": report["arms"], "baselines": baselines}, default=str))


if __name__ == "__main__":
    main()
