#!/usr/bin/env python
"""The paper's simulated experiment (Appendix, "Longer Training in Simulation"): Reposition-v0, the 3-prong
pushed from anywhere on the table back to the centre, ground-truth reward (solved ~ -20 per episode), RLPD
with the buffer initialised from earlier replay data vs RLPD from scratch, several seeds.

    python scripts/reproduce_sim_reposition.py                               # CPU default, ~30 min on 2 cores
    python scripts/reproduce_sim_reposition.py --steps=30000 --seeds='[0,1,2,3]' --jobs=4
    python scripts/reproduce_sim_reposition.py --prior=learned --prior_steps=100000  # prior from an RLPD run

Stage 1 writes the prior replay as a LeRobot dataset. `prior=scripted` (the CPU default) records noisy
episodes of the scripted pusher (`sim.scripted.ScriptedPush`, Gaussian action noise) standing in for the
replay of an earlier run that had learned the task: at CPU scale RLPD from scratch never touches the object
(uniform random wrist targets rarely reach it), so a from-scratch prior run would hold no information.
`prior=learned` trains that earlier run instead (seed `prior_seed`), the paper's procedure, for a GPU or a
long CPU run. Stage 2 trains `buffer_init` (the prior dataset seeds the prior buffer, 50/50 batches) and
`scratch` for every seed. Runs go `jobs` at a time, each a Ray task with cores/jobs torch threads
(`--ray_address`: a cluster); finished runs are reused. Both arms use the paper's UTD 4 (its baseline also
dropped to UTD 1), so the difference is the buffer alone. Writes
<output_dir>/report_<threshold>/{curves.png,results.md,results.json} for each return threshold.

`--env` runs the same comparison on any Gymnasium task with `prior=learned`, e.g. the learner's check task:

    python scripts/reproduce_sim_reposition.py --env=Pendulum-v1 --prior=learned --prior_steps=3000 \
      --steps=2500 \
      --start_steps=300 --eval_every=250 --eval_episodes=3 --policy.utd_ratio=2 --policy.batch_size=128 \
      --policy.actor_hidden_dims='[64,64]' --policy.critic_hidden_dims='[64,64]' \
      --policy.init_temperature=null \
      --thresholds='[-400,-200]' --seeds='[0,1,2]' --output_dir=outputs/reproduce/pendulum
"""


import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import draccus

from reboot_lerobot.learner.policy_config import SimExperimentRLPDConfig

ENV = "RebootHand/Reposition-v0"


@dataclass
class RepositionConfig:
    output_dir: str = "outputs/reproduce/sim_reposition"
    env: str = ENV
    steps: int = 6_000  # budget of every compared run
    prior: str = "scripted"  # scripted: noisy scripted-pusher episodes; learned: an RLPD run from scratch
    prior_steps: int = 10_000  # transitions in the prior dataset (scripted: whole 100-step episodes)
    prior_noise: float = 0.1  # scripted: Gaussian action noise, as a fraction of each action's half-range
    prior_seed: int = 100
    seeds: list[int] = field(default_factory=lambda: [0, 1])
    start_steps: int = 1000
    eval_every: int = 1000
    eval_episodes: int = 5
    # Episode-return thresholds (mean over evaluation episodes): leaving the object where it starts returns
    # about -55 (-62 on the 5 evaluation starts of seed 0), the noisy scripted prior -39 on average, the
    # scripted pusher -15 to -30; the paper calls -20 solved.
    thresholds: list[float] = field(default_factory=lambda: [-45.0, -35.0])
    jobs: int = 2
    ray_address: str | None = None  # a Ray cluster ("auto", "ray://<head>:10001"); None: a local Ray here
    # Every run's RLPD config (--policy.utd_ratio, --policy.batch_size, --policy.actor_hidden_dims, ...). The
    # SAC temperature at the start is 0.01: RLPD's 1.0 suits rewards of order 1-10 per step; Reposition's are
    # about -0.5 (-5 x metres), so at 1.0 the entropy bonus of a 19-D action outweighs any push for thousands
    # of updates.
    policy: SimExperimentRLPDConfig = field(default_factory=SimExperimentRLPDConfig)


def _env_kwargs(env: str) -> dict:
    return {"render_images": False, "include_object_state": True} if env.startswith("RebootHand/") else {}


def _scale(cfg: RepositionConfig):
    from reboot_lerobot.loop.gym_experiments import GymBufferInitScale

    return GymBufferInitScale(
        env=cfg.env,
        env_kwargs=_env_kwargs(cfg.env),
        steps=cfg.steps,
        prior_steps=cfg.prior_steps,
        prior_seed=cfg.prior_seed,
        start_steps=cfg.start_steps,
        eval_every=cfg.eval_every,
        eval_episodes=cfg.eval_episodes,
    )


def record_scripted_prior(root: Path, transitions: int, noise: float, seed: int) -> dict[str, float]:
    """Noisy scripted-pusher episodes as a LeRobot replay dataset in the gym trainer's schema."""
    import gymnasium as gym
    import numpy as np

    import reboot_lerobot.sim  # noqa: F401
    from reboot_lerobot.learner.gym_train import GymTrainConfig, open_replay_writer, replay_schema
    from reboot_lerobot.learner.obs import features_from_space, gym_obs_to_frame
    from reboot_lerobot.sim.scripted import ScriptedPush

    env = gym.make(ENV, render_images=False, include_object_state=True)
    space, act = env.observation_space, env.action_space
    schema = replay_schema(features_from_space(space), act.shape[0])
    writer_cfg = GymTrainConfig(env=ENV, seed=seed, replay_root=root, replay_repo_id="local/reposition_prior")
    replay = open_replay_writer(writer_cfg, schema, int(env.metadata.get("render_fps") or 10))
    rng = np.random.default_rng(seed)
    half = (act.high - act.low) / 2
    returns: list[float] = []
    steps = 0
    while steps < transitions:
        obs, _ = env.reset(seed=seed + len(returns))
        pusher, frame, total, done, t = (
            ScriptedPush(env.unwrapped.sim),
            gym_obs_to_frame(obs, space),
            0.0,
            False,
            0,
        )
        while not done:
            a = np.clip(pusher.action(t) + rng.normal(0.0, noise, act.shape) * half, act.low, act.high)
            obs, r, term, trunc, info = env.step(a.astype(np.float32))
            replay.add_step(frame, a, float(r), success=bool(info.get("success", False)))
            frame, total, done, t = gym_obs_to_frame(obs, space), total + float(r), term or trunc, t + 1
            if done:
                replay.end_episode(frame, term, trunc)
        returns.append(total)
        steps += t
    replay.writer.close()
    env.close()
    stats = {"episodes": len(returns), "transitions": steps, "return_mean": float(np.mean(returns)),
             "return_min": float(np.min(returns)), "return_max": float(np.max(returns))}
    (root.parent / "done.json").write_text(json.dumps(stats))
    return stats


@draccus.wrap()
def main(cfg: RepositionConfig) -> None:
    import reboot_lerobot.sim  # noqa: F401  (registers the RebootHand/* envs)
    from reboot_lerobot.loop.gym_experiments import gym_buffer_init_runs
    from reboot_lerobot.loop.harness import run_arms
    from reboot_lerobot.loop.report import write_report

    root = Path(cfg.output_dir) / "runs"
    prior_out = root / "prior" / f"seed{cfg.prior_seed}"
    if cfg.prior not in ("scripted", "learned"):
        raise ValueError(f"prior={cfg.prior!r}: choose scripted or learned")
    if cfg.prior == "scripted" and cfg.env != ENV:
        raise ValueError(
            f"prior=scripted needs the scripted pusher of {ENV}; use prior=learned for {cfg.env}"
        )
    # stage 1: the prior dataset; a learned prior is the harness's `prior` arm, which buffer_init comes after
    # (the scratch runs fill the free workers meanwhile)
    if cfg.prior == "scripted" and not (prior_out / "done.json").exists():
        print("scripted prior:", record_scripted_prior(prior_out / "replay", cfg.prior_steps, cfg.prior_noise,
                                                      cfg.prior_seed), flush=True)
    runs = gym_buffer_init_runs(_scale(cfg), cfg.seeds, root, learned_prior=cfg.prior == "learned",
                                prior_root=str(prior_out / "replay"),
                                torch_threads=max(1, (os.cpu_count() or 1) // cfg.jobs), policy=cfg.policy)
    rows = run_arms(runs, root, jobs=cfg.jobs, ray_address=cfg.ray_address)
    results = {"buffer_init": rows["buffer_init"], "scratch": rows["scratch"]}
    for threshold in cfg.thresholds:
        out = Path(cfg.output_dir) / f"report_{threshold:g}"
        report = write_report(results, out, threshold, f"{cfg.env}: buffer init vs scratch, return >= "
                              f"{threshold:g}", [("buffer_init", "scratch")], cfg.steps, metric="eval_return")
        print((out / "results.md").read_text())
        print(json.dumps(report["speedups"]))


if __name__ == "__main__":
    main()
