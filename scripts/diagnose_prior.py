#!/usr/bin/env python
"""What a prior buffer holds for a new task, and how a trained critic values it: measurements, not guesses, of
what limits a buffer-initialisation speed-up (state-based sim runs with the ground-truth reward).

    python scripts/diagnose_prior.py --run=outputs/reproduce/positive_control/runs/buffer_init/seed0 \
        --prior=outputs/reproduce/positive_control/runs/source/seed100/replay --task=three_prong_pose_b

Reports, for the prior and for the run's own (online) replay: transitions, episodes, the share of episodes
that pass through the new task's goal (goal angle <= 5 deg at some step) and that end there, the mean new-task
reward; and the trained critic's mean Q(s, pi(s)) on prior states and on online states (ensemble mean, the
policy's mode). Prints one JSON line and writes <run>/prior_diagnosis.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch


def replay_summary(root: Path, task: str, rng: np.random.Generator, image_size: int) -> tuple[dict, dict]:
    """Per-dataset statistics and a sample of its states (policy inputs) for the critic."""
    from reboot_lerobot.data.prior import PriorSource, PriorSpec, load_prior
    from reboot_lerobot.hand.features import CAMERAS
    from reboot_lerobot.loop.reward_source import GroundTruthReward, in_hand_palm_centre
    from reboot_lerobot.tasks import TASK_OBJECT, goal_angles_deg

    spec = PriorSpec(cameras=CAMERAS, image_size=image_size, include_env_state=True)
    data = load_prior([PriorSource(root=str(root), relabel=True)], expected=spec, rng=rng)
    env = data.observations["observation.environment_state"]
    nxt = env[data.next_obs_index]
    angle = goal_angles_deg(task, nxt[:, 3:7].astype(np.float64))
    reward = GroundTruthReward(task, in_hand_palm_centre(TASK_OBJECT[task]))(
        {"observation.environment_state": nxt}
    )
    ends = np.flatnonzero(np.asarray(data.terminated) | np.asarray(data.truncated))
    starts = np.concatenate([[0], ends[:-1] + 1])
    through = [bool((angle[s:e + 1] <= 5.0).any()) for s, e in zip(starts, ends)]
    at_end = [bool(angle[e] <= 5.0) for e in ends]
    stats = {"transitions": int(len(angle)), "episodes": int(len(ends)),
             "episodes_through_goal": round(float(np.mean(through)), 3) if len(ends) else None,
             "episodes_ending_at_goal": round(float(np.mean(at_end)), 3) if len(ends) else None,
             "steps_within_5deg": round(float(np.mean(angle <= 5.0)), 4),
             "mean_goal_angle_deg": round(float(angle.mean()), 2),
             "mean_new_task_reward": round(float(reward.mean()), 4)}
    pick = rng.choice(len(data.obs_index), size=min(4096, len(data.obs_index)), replace=False)
    states = {k: v[data.obs_index[pick]] for k, v in data.observations.items()}
    return stats, states


@torch.no_grad()
def mean_q(policy, states: dict[str, np.ndarray]) -> float:
    batch = {k: torch.from_numpy(np.asarray(states[k], np.float32)) for k in policy.config.input_features}
    policy.eval()
    z = policy.encode(batch)
    return float(policy.q_values(z, policy.actor.mode(z)).mean())


def main(argv: list[str] | None = None) -> int:
    from lerobot_policy_rlpd import RLPDPolicy

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--run", required=True, type=Path, help="a finished reboot-train run (checkpoints/, replay/)"
    )
    ap.add_argument(
        "--prior", required=True, type=Path, help="the prior replay dataset the run was seeded with"
    )
    ap.add_argument("--task", required=True)
    ap.add_argument("--image_size", type=int, default=64, help="the runs' camera size (SimScale.image_size)")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    prior, prior_states = replay_summary(args.prior, args.task, rng, args.image_size)
    online, online_states = replay_summary(args.run / "replay", args.task, rng, args.image_size)
    policy = RLPDPolicy.from_pretrained(str(args.run / "checkpoints" / "last" / "policy"))
    out = {
        "run": str(args.run),
        "prior_root": str(args.prior),
        "task": args.task,
        "prior": prior,
        "online": online,
        "prior_to_online_transitions": round(prior["transitions"] / max(online["transitions"], 1), 3),
        "q_mean_prior_states": round(mean_q(policy, prior_states), 3),
        "q_mean_online_states": round(mean_q(policy, online_states), 3),
    }
    (args.run / "prior_diagnosis.json").write_text(json.dumps(out, indent=2))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
