import glob
import json
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from reboot_lerobot.tasks import goal_angles_deg

for root in sys.argv[1:]:
    fs = sorted(glob.glob(root + '/data/**/*.parquet', recursive=True))
    t = pa.concat_tables([pq.read_table(f, columns=['observation.environment_state', 'observation.state',
                                                    'episode_index']) for f in fs])
    g = np.stack(t.column('observation.environment_state').to_numpy(zero_copy_only=False))
    q = np.stack(t.column('observation.state').to_numpy(zero_copy_only=False))[:, :16]
    a = goal_angles_deg('three_prong_pose_a', g[:, 3:7].astype(float))
    print(
        json.dumps(
            {
                "set": root.split("/")[-1],
                "frames": len(a),
                "rounds": int(len(np.unique(t.column("episode_index")))),
                "within_5deg": round(float((a <= 5).mean()), 3),
                "angle_median_p90_max": np.percentile(a, [50, 90, 100]).round(1).tolist(),
                "joint_std_rad": round(float(q.std(0).mean()), 3),
                "object_x_mm_p5_p95": (np.percentile(g[:, 0], [5, 95]) * 1000).round(0).tolist(),
            }
        )
    )
