"""Per-frame reward of a classifier on seed1's replay against angle, object position and tilt (diagnostic)."""
import sys
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.io_utils import load_info
from scipy.stats import spearmanr

from reboot_lerobot.data.reader import read_frames
from reboot_lerobot.rewards import load_vice
from reboot_lerobot.rewards.frames import index_table
from reboot_lerobot.tasks import goal_angles_deg

torch.set_num_threads(1)
root = Path('/work/vice26/replay_pose_a_seed1_copy1')
info = load_info(root).to_dict()
table = index_table(root)
for name in sys.argv[1:]:
    reward = load_vice(f'/work/vice26/vice/{name}/pretrained_model')
    rows = np.arange(len(table))
    fr = read_frames(root, info, table, rows, [*reward.image_keys, 'observation.environment_state'])
    lp = np.asarray(reward({k: fr[k] for k in reward.image_keys}), float)
    es = fr['observation.environment_state'].astype(float)
    a = goal_angles_deg('three_prong_pose_a', es[:, 3:7])
    ep = table.column('episode_index').to_numpy()
    np.savez(
        f"/work/vice26/eval/{name}/perframe.npz", logp=lp, angle=a, x=es[:, 0], y=es[:, 1], z=es[:, 2], ep=ep
    )
    res = lp - np.poly1d(np.polyfit(a, lp, 3))(a)
    print(
        name,
        "overall",
        round(spearmanr(lp, -a).statistic, 3),
        "resid~x",
        round(spearmanr(res, es[:, 0]).statistic, 3),
        "resid~y",
        round(spearmanr(res, es[:, 1]).statistic, 3),
        "resid~z",
        round(spearmanr(res, es[:, 2]).statistic, 3),
    )
    within = [spearmanr(lp[ep == e], -a[ep == e]).statistic for e in np.unique(ep) if np.ptp(a[ep == e]) > 10]
    print('  within-episode spearman median', round(float(np.nanmedian(within)), 3), 'n', len(within))
    epm = np.array([[lp[ep == e].mean(), a[ep == e].mean()] for e in np.unique(ep)])
    print('  episode-mean spearman', round(spearmanr(epm[:, 0], -epm[:, 1]).statistic, 3))
    import json
    out = {
        "spearman": round(spearmanr(lp, -a).statistic, 3),
        "resid_x": round(spearmanr(res, es[:, 0]).statistic, 3),
        "resid_y": round(spearmanr(res, es[:, 1]).statistic, 3),
        "within_episode_median": round(float(np.nanmedian(within)), 3),
        "within_episodes": len(within),
        "episode_mean": round(spearmanr(epm[:, 0], -epm[:, 1]).statistic, 3),
    }
    Path(f'/work/vice26/eval/{name}/diag.json').write_text(json.dumps(out))
