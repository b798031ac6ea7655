#!/usr/bin/env python
"""What has a run's critic learned? Q of a probe dataset's own actions against the policy's mode and uniform
random actions, on the probe's states, and how Q tracks the probe's discounted return-to-go.

    python scripts/probe_critic.py --checkpoint=<run>/checkpoints/last --probe=<expert run>/replay

Why: a run that stalls can lack the data (its critic ranks an expert's actions no higher than random ones: it
has never seen what they lead to) or the ability to learn (its critic has seen them and still cannot tell).
Probing a scratch run with an expert's replay, e.g. the lookahead controller's (`scripts/reproduce_skill.py
--arms='[expert_prior]'` records one), separates the two. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

import reboot_lerobot  # noqa: F401
from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.reader import read_columns


def returns_to_go(rewards: np.ndarray, episodes: np.ndarray, discount: float) -> np.ndarray:
    """Discounted sum of each step's reward and the rest of its episode's (cut where the episode was cut)."""
    out = np.zeros_like(rewards, dtype=np.float64)
    for ep in np.unique(episodes):
        acc = 0.0
        for i in np.flatnonzero(episodes == ep)[::-1]:
            acc = rewards[i] + discount * acc
            out[i] = acc
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--checkpoint", type=Path, required=True, help="a run's checkpoints/<step> (or last) folder"
    )
    ap.add_argument("--probe", type=Path, required=True, help="a replay dataset root whose actions to score")
    ap.add_argument("--states", type=int, default=2000, help="probe states drawn (without replacement)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    from lerobot_policy_rlpd import RLPDPolicy

    if not (args.checkpoint / "policy" / "config.json").is_file():
        ap.error(
            f"--checkpoint={args.checkpoint}: no policy/config.json there; give a run's checkpoints/<step>"
        )
    policy = RLPDPolicy.from_pretrained(str(args.checkpoint / "policy")).eval()
    vectors = [k for k in (S.STATE, S.ENV_STATE) if k in policy.config.input_features]
    if len(vectors) != len(policy.config.input_features):
        ap.error("the policy reads camera images; this probe scores state policies only")
    t = read_columns(args.probe, ["index", *vectors, S.ACTION, S.REWARD, "episode_index", S.IS_FINAL_OBS])
    keep = ~t[S.IS_FINAL_OBS].to_numpy(zero_copy_only=False)
    col = {
        k: np.stack(t[k].to_numpy(zero_copy_only=False))[keep].astype(np.float32)
        for k in [*vectors, S.ACTION]
    }
    rewards, episodes = t[S.REWARD].to_numpy()[keep], t["episode_index"].to_numpy()[keep]
    g = returns_to_go(rewards, episodes, float(policy.config.discount))
    idx = np.random.default_rng(args.seed).choice(len(g), min(args.states, len(g)), replace=False)
    obs = {k: torch.from_numpy(col[k][idx]) for k in vectors}
    low, high = (
        torch.tensor(v, dtype=torch.float32) for v in (policy.config.action_low, policy.config.action_high)
    )
    with torch.no_grad():
        z = policy.encode(obs)

        def q(action: torch.Tensor) -> np.ndarray:  # the ensemble's mean
            return policy.q_values(z, policy.to_unit_action(action)).mean(0).squeeze(-1).float().numpy()

        q_probe = q(torch.from_numpy(col[S.ACTION][idx]))
        q_mode = q(policy.select_action(obs))
        rand = torch.rand(len(idx), low.shape[0], generator=torch.Generator().manual_seed(args.seed))
        q_random = q(low + (high - low) * rand)
    print(json.dumps({
        "checkpoint": str(args.checkpoint), "probe": str(args.probe), "states": len(idx),
        "q_probe_actions": round(float(q_probe.mean()), 2), "q_policy_mode": round(float(q_mode.mean()), 2),
        "q_random_actions": round(float(q_random.mean()), 2),
        "probe_beats_mode": round(float(np.mean(q_probe > q_mode)), 3),
        "probe_beats_random": round(float(np.mean(q_probe > q_random)), 3),
        "probe_return_to_go": round(float(g[idx].mean()), 2),
        "corr_q_probe_return": round(float(np.corrcoef(q_probe, g[idx])[0, 1]), 3),
    }))


if __name__ == "__main__":
    main()
