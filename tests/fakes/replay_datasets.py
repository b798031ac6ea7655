"""A small replay dataset written through the project's writer: numbered states, actions and rewards (100 x
episode + step) so that tests can check which rows a reader returned."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.writer import EpisodeWriter, ReplayWriter


def write_replay_dataset(root: Path, size: int = 16, episodes: int = 3, steps: int = 10, fps: int = 10,
           cameras=("overhead", "palm"), source=S.RewardSource.VICE_FROZEN, action_dim: int = 16) -> Path:
    feats = S.replay_features(size, cameras=cameras, action_dim=action_dim)
    rng = np.random.default_rng(0)
    with EpisodeWriter(root, "local/prior", feats, fps=fps, background=False, card=False,
                       reboot_meta={"kind": "replay"}) as w:
        rw = ReplayWriter(w, "t_pipe")
        for ep in range(episodes):
            def obs(t, ep=ep):
                o = {S.STATE: np.full(19, 100 * ep + t, np.float32)}
                for c in cameras:
                    o[S.image_key(c)] = rng.integers(0, 255, (size, size, 3), dtype=np.uint8)
                return o
            for t in range(steps):
                rw.add_step(
                    obs(t), np.full(action_dim, 100 * ep + t), float(100 * ep + t), reward_source=source
                )
            rw.end_episode(obs(steps), terminated=ep == 0, truncated=ep != 0)
    return root
