"""The robot side of a two-process run (`--transport.role=actor`): the same acting step as the local loop
(`acting.Acting`), its episodes streamed to the learner, the learner's newest weights loaded before each one.

The actor keeps no data of its own: the learner records, learns, evaluates and checkpoints. It keeps the
learner's schedule by counting only the episodes the learner took, so both sides evaluate at the same steps.
"""

from __future__ import annotations

import numpy as np
from lerobot.robots.utils import make_robot_from_config

from reboot_lerobot.loop.acting import Acting
from reboot_lerobot.loop.actor import (
    ActingSettings,
    InHandActor,
    load_drop_detector,
    policy_act,
    robot_image_size,
)
from reboot_lerobot.loop.config import RebootTrainConfig
from reboot_lerobot.loop.policy_setup import build_policy
from reboot_lerobot.loop.reset_source import make_resetter
from reboot_lerobot.progress import progress_bar
from reboot_lerobot.seeding import torch_generator

# Episodes the learner may refuse in a row before the actor stops (both sides started with different configs).
MAX_REJECTED_IN_A_ROW = 10


def run_actor(cfg: RebootTrainConfig) -> int:
    """Resets, in-hand episodes with the latest weights from the learner, evaluation rounds every `eval_every`
    steps; every episode is streamed to the learner. Returns the env steps the learner took."""
    from reboot_lerobot.loop.preflight import check_before_start
    from reboot_lerobot.loop.remote import ActorEndpoint
    from reboot_lerobot.loop.transport_auth import load_token

    rng = np.random.default_rng(cfg.seed + 7919)  # the actor's own stream: exploration noise, random warm-up
    generator = torch_generator(cfg.seed, "actor-exploration", cfg.policy.device)
    token = load_token(cfg.transport.token_file)  # before the robot connects
    check_before_start(cfg)
    drop_detector = load_drop_detector(cfg)
    policy = build_policy(cfg.policy, cfg.learner, cfg.reward.type, robot_image_size(cfg))
    robot = make_robot_from_config(cfg.robot)
    robot.connect()
    try:
        resetter = make_resetter(cfg.reset, robot, rng, cfg.policy.device)
        endpoint = ActorEndpoint(cfg.transport.host, cfg.transport.port, token)
    except BaseException:
        robot.disconnect()
        raise
    act = policy_act(policy, cfg.policy.device, rng, generator)
    actor = InHandActor(ActingSettings.from_config(cfg), robot, act, drop_detector)
    acting = Acting(actor, resetter, cfg.reset, cfg.eval_episodes)
    counters = {"reset_attempts": 0, "reset_failures": 0}
    steps, next_eval, rejected = 0, cfg.eval_every, 0
    try:
        with progress_bar(total=cfg.total_env_steps, desc=f"reboot-train actor {cfg.task}",
                          unit="step") as bar:
            while steps < cfg.total_env_steps:
                weights = endpoint.latest_weights()
                if weights is not None:
                    policy.load_state_dict(weights)
                episode = acting.training_episode(steps, counters)
                if episode is None:
                    continue
                if not endpoint.send_episode(episode):  # the learner counts only what it took: same schedule
                    rejected += 1
                    if rejected >= MAX_REJECTED_IN_A_ROW:
                        raise RuntimeError(f"the learner rejected {rejected} episodes in a row (its log says "
                                           f"why); are both sides started with the same config?")
                    continue
                rejected = 0
                steps += episode.num_steps
                bar.update(episode.num_steps)
                if steps >= next_eval:
                    next_eval += cfg.eval_every
                    for evaluated in acting.eval_episodes(cfg.eval_episodes, steps):
                        endpoint.send_episode(evaluated, is_eval=True)
    finally:
        endpoint.close()
        robot.disconnect()
    return steps
