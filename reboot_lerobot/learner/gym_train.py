"""RLPD on any Gymnasium environment with Box or Dict(Box, image) observations, to check the learner on
standard tasks independently of the hand: random start steps, one update (UTD critic steps) per env step after
them, a deterministic evaluation every `eval_every` steps printed as one JSON line and appended to `eval.csv`
in the loop's schema (`env_steps`, `wall_s`, then the metrics: `eval_return`, `eval_return_std`,
`updates_per_s`), so the experiment harness reads both trainers alike; a learning curve as CSV + PNG.

Buffer initialisation works here too, through the same data layer as `reboot-train`: `replay_root` writes
every training episode to a LeRobot replay dataset (frozen environment rewards, sealed per episode), and
`prior` seeds a prior buffer from such datasets, sampled `prior_fraction` of every batch. This is how the
paper's simulated experiment (Appendix, "Longer Training in Simulation": Reposition-v0, buffer initialisation
vs from scratch) runs.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy

from reboot_lerobot.checks import check_fields, check_losses, require
from reboot_lerobot.progress import progress_bar
from reboot_lerobot.seeding import torch_generator
from reboot_lerobot.tasks import EVAL_SEED_BASE

from .buffer import MixedSampler, ReplayBuffer
from .metrics import MetricsLog
from .obs import features_from_space, gym_obs_to_batch, gym_obs_to_frame
from .policy_config import plain_rlpd_config
from .prior_config import PriorSourceConfig
from .rlpd import RLPDLearner


@dataclass
class GymTrainConfig:
    env: str = "Pendulum-v1"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    steps: int = 10_000
    start_steps: int = 1000  # uniform random actions, no updates
    eval_every: int = 1000
    eval_episodes: int = 5
    seed: int = 0
    buffer_capacity: int = 1_000_000
    output_dir: Path = Path("outputs/rl_gym")
    # 1 is fastest on a busy shared CPU; applied by the entry points (`tune_for_training`), not by train_gym
    torch_threads: int | None = None
    # RLPD's config, nested as lerobot-train nests `policy` (--policy.utd_ratio=2, --policy.actor_hidden_dims=[64,64]);
    # the features and action bounds come from the env when the policy is built.
    policy: RLPDConfig = field(default_factory=RLPDConfig)
    progress: bool = True
    # Buffer initialisation: earlier runs' replay datasets (their frozen rewards are kept; a gym env has no
    # reward function to relabel with), `prior_fraction` of every batch.
    prior: list[PriorSourceConfig] = field(default_factory=list)
    prior_fraction: float = 0.5
    # Write every training episode to this LeRobot replay dataset, ready to be a later run's prior.
    replay_root: Path | None = None
    replay_repo_id: str | None = None  # default: local/rl_gym_<env>

    def __post_init__(self) -> None:
        for p in self.prior:
            if p.reward != "frozen":
                raise ValueError(
                    f"prior source {p.root or p.repo_id}: reward={p.reward!r}, but reboot-rl-gym has no "
                    "reward function to relabel with; use reward=frozen"
                )
        if not 0.0 <= self.prior_fraction < 1.0:
            raise ValueError(f"prior_fraction={self.prior_fraction} must be in [0, 1)")
        for name in ("steps", "eval_every", "eval_episodes", "buffer_capacity"):  # `policy` checks its own
            require(getattr(self, name) >= 1, name, getattr(self, name), ">= 1")
        require(self.start_steps >= 0, "start_steps", self.start_steps, ">= 0")
        check_fields(self, seed=">=0", torch_threads=">=1?")


def make_policy(env: gym.Env, cfg: GymTrainConfig) -> RLPDPolicy:
    space = env.action_space
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise TypeError(f"RLPD needs a 1-D Box action space; {cfg.env} has {space}")
    if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        raise ValueError(f"{cfg.env}: the action space must be bounded to scale tanh actions; got {space}")
    pcfg = plain_rlpd_config(
        cfg.policy,
        input_features=features_from_space(env.observation_space),
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=space.shape)},
        action_low=space.low.astype(float).tolist(),
        action_high=space.high.astype(float).tolist(),
    )
    return RLPDPolicy(pcfg)


def _to_torch(batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(v) for k, v in batch.items()}


def evaluate(policy: RLPDPolicy, env: gym.Env, episodes: int, seed: int) -> list[float]:
    """Deterministic (tanh-Gaussian mode) returns of `episodes` episodes."""
    policy.eval()
    returns = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        done, total = False, 0.0
        while not done:
            action = policy.select_action(_to_torch(gym_obs_to_batch(obs, env.observation_space)))[0].numpy()
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    policy.train()
    return returns


def write_curve(rows: list[dict[str, float]], out_dir: Path, title: str) -> None:
    """learning_curve.csv and learning_curve.png (mean +- std of the evaluation returns)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / "learning_curve.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["step"] for r in rows])
    mean = np.array([r["eval_return_mean"] for r in rows])
    std = np.array([r["eval_return_std"] for r in rows])
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=120)
    ax.plot(steps, mean, marker="o")
    ax.fill_between(steps, mean - std, mean + std, alpha=0.25)
    ax.set(xlabel="environment steps", ylabel="eval return", title=title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_dir / "learning_curve.png")
    plt.close(fig)


def replay_schema(input_features: dict[str, PolicyFeature], action_dim: int) -> dict:
    """The replay-dataset features for a gym env's observations (hand names where the sizes are the
    hand's)."""
    from reboot_lerobot.data import schemas as S

    cams = tuple(k.removeprefix(S.IMAGE_PREFIX) for k in input_features if k.startswith(S.IMAGE_PREFIX))
    sizes = {input_features[S.image_key(c)].shape[1] for c in cams}
    if len(sizes) > 1:
        raise ValueError(
            f"cameras have different image sizes {sizes}; the replay dataset needs one square size"
        )
    feats = S.replay_features(sizes.pop() if sizes else 128, cameras=cams,
                              include_env_state=S.ENV_STATE in input_features, action_dim=action_dim)
    for key in (S.STATE, S.ENV_STATE):
        if key in input_features:
            dim = int(input_features[key].shape[0])
            if feats[key]["shape"] != (dim,):
                feats[key] = {"dtype": "float32", "shape": (dim,), "names": [f"{key.split('.')[-1]}_{i}"
                                                                           for i in range(dim)]}
    return feats


def open_replay_writer(cfg: GymTrainConfig, features: dict, fps: int):
    """The run's replay dataset (`cfg.replay_root`), episodes sealed as they end."""
    from reboot_lerobot.data.writer import EpisodeWriter, ReplayWriter

    repo_id = cfg.replay_repo_id or "local/rl_gym_" + cfg.env.replace("/", "_").replace("-", "_").lower()
    meta = {"kind": "replay", "task": cfg.env, "reward_type": "env", "collected_by": "reboot-rl-gym",
            "seed": cfg.seed, "prior_sources": [p.root or p.repo_id for p in cfg.prior]}
    writer = EpisodeWriter(cfg.replay_root, repo_id, features, fps=fps, robot_type=None, reboot_meta=meta)
    return ReplayWriter(writer, task=cfg.env)


def _load_prior(cfg: GymTrainConfig, features: dict, fps: int, keys: list[str], rng) -> ReplayBuffer | None:
    if not cfg.prior:
        return None
    from reboot_lerobot.data.prior import load_prior

    sources = [p.to_source() for p in cfg.prior]  # frozen only (checked in GymTrainConfig)
    return ReplayBuffer.from_prior(load_prior(sources, expected=features, rng=rng, fps=fps), keys=keys)


def train_gym(cfg: GymTrainConfig, log: Callable[[str], None] = print) -> list[dict[str, float]]:
    """Train RLPD on `cfg.env` (from scratch, or with a prior buffer); returns the evaluation rows (also
    printed as JSON lines)."""
    torch.manual_seed(cfg.seed)
    env, eval_env = gym.make(cfg.env, **cfg.env_kwargs), gym.make(cfg.env, **cfg.env_kwargs)
    env.action_space.seed(cfg.seed)
    policy = make_policy(env, cfg)
    pcfg = policy.config
    learner = RLPDLearner(policy, seed=cfg.seed)
    space = env.observation_space
    buffer = ReplayBuffer.from_features(
        min(cfg.buffer_capacity, cfg.steps), policy.config.input_features, policy.config.action_dim
    )
    rng = np.random.default_rng(cfg.seed)
    schema = replay_schema(policy.config.input_features, policy.config.action_dim)
    fps = int(env.metadata.get("render_fps") or 10)
    prior = _load_prior(cfg, schema, fps, sorted(policy.config.input_features), rng)
    sampler = MixedSampler(
        buffer, prior=prior, prior_fraction=cfg.prior_fraction if prior is not None else 0.0
    )
    replay = open_replay_writer(cfg, schema, fps) if cfg.replay_root is not None else None
    gen = torch_generator(cfg.seed, "exploration", policy.config.device or "cpu")
    rows: list[dict[str, float]] = []
    out = Path(cfg.output_dir)
    (out / "eval.csv").unlink(missing_ok=True)  # a gym run starts over; it does not resume
    metrics = MetricsLog(out, tensorboard=False)
    obs, _ = env.reset(seed=cfg.seed)
    frame = gym_obs_to_frame(obs, space)
    t0, n_updates, update_time = time.perf_counter(), 0, 0.0
    for step in progress_bar(
        range(cfg.steps), desc=f"rlpd {cfg.env}", disable=not cfg.progress, mininterval=2.0
    ):
        if step < cfg.start_steps:
            action = env.action_space.sample()
        else:
            action = policy.sample_action(_to_torch({k: v[None] for k, v in frame.items()}), gen)[0].numpy()
        next_obs, reward, terminated, truncated, info = env.step(action)
        next_frame = gym_obs_to_frame(next_obs, space)
        buffer.add_transition(frame, action, float(reward), next_frame, terminated, truncated)
        if replay is not None:
            replay.add_step(frame, action, float(reward), success=bool(info.get("success", False)))
            if terminated or truncated:
                replay.end_episode(next_frame, terminated, truncated)
        if terminated or truncated:
            obs, _ = env.reset()
            frame = gym_obs_to_frame(obs, space)
        else:
            frame = next_frame
        if step >= cfg.start_steps:
            tu = time.perf_counter()
            stats = learner.update(
                sampler.sample(pcfg.batch_size * pcfg.utd_ratio, rng, minibatches=pcfg.utd_ratio)
            )
            update_time += time.perf_counter() - tu
            n_updates += 1
            check_losses(stats, n_updates)  # a NaN stops the run with the loss named
        if (step + 1) % cfg.eval_every == 0 or step + 1 == cfg.steps:
            returns = evaluate(policy, eval_env, cfg.eval_episodes, seed=EVAL_SEED_BASE + cfg.seed)
            row = {
                "step": step + 1,
                "eval_return_mean": float(np.mean(returns)),
                "eval_return_std": float(np.std(returns)),
                "updates_per_s": n_updates / update_time if update_time else 0.0,
                "wall_s": time.perf_counter() - t0,
            }
            rows.append(row)
            metrics.log_eval(
                {
                    "env_steps": row["step"],
                    "wall_s": row["wall_s"],
                    "eval_return": row["eval_return_mean"],
                    "eval_return_std": row["eval_return_std"],
                    "updates_per_s": row["updates_per_s"],
                }
            )
            log(json.dumps(row))
    env.close()
    eval_env.close()
    if replay is not None:
        replay.discard_episode()  # an episode cut by the step budget is not stored half-done
        replay.writer.close()
    metrics.close()
    write_curve(rows, out, f"RLPD on {cfg.env}")
    policy.save_pretrained(out / "policy")
    return rows
