"""A compiled learner in a tuned process (`machine_tuning.tune_for_training`, as the entry points call it)
never runs kernels that inductor's shared cache holds for another torch thread count.

torch 2.11 bakes the thread count into CPU kernels but not into its FX-graph cache key, so without the pin a
1-thread run loads a 2-thread run's kernels (two OpenMP threads per kernel, oversubscribed cores when runs
share the machine). Real compiles in fresh processes sharing one cache folder, counted by inductor's own cache
counters.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

_BUILD_AND_UPDATE = """
import json, sys
import torch
from reboot_lerobot.learner.machine_tuning import tune_for_training
tune_for_training(int(sys.argv[1]), "cpu", compiled=True)
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy
from torch._dynamo.utils import counters
from reboot_lerobot.learner.rlpd import RLPDLearner
import torch._inductor.config as inductor_config

cfg = RLPDConfig(input_features={"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(5,))},
                 output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(3,))},
                 actor_hidden_dims=[16, 16], critic_hidden_dims=[16, 16], num_critics=4, batch_size=8,
                 utd_ratio=1, compile=True)
learner = RLPDLearner(RLPDPolicy(cfg), seed=0)
n = 8
obs = {"observation.state": torch.randn(n, 5)}
batch = {"observations": obs, "next_observations": {"observation.state": torch.randn(n, 5)},
         "actions": torch.rand(n, 3) * 2 - 1, "rewards": torch.randn(n), "terminated": torch.zeros(n, dtype=torch.bool),
         "truncated": torch.zeros(n, dtype=torch.bool), "relabel": torch.zeros(n, dtype=torch.bool)}
learner.update(batch)
print(json.dumps({"hits": counters["inductor"]["fxgraph_cache_hit"], "misses": counters["inductor"]["fxgraph_cache_miss"],
                  "cpp_threads": inductor_config.cpp.threads}))
"""  # noqa: E501


def _run(threads: int, cache: str) -> dict:
    env = {**os.environ, "TORCHINDUCTOR_CACHE_DIR": cache, "OMP_NUM_THREADS": str(threads)}
    out = subprocess.run(
        [sys.executable, "-c", _BUILD_AND_UPDATE, str(threads)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_runs_with_other_thread_counts_do_not_share_compiled_kernels(tmp_path):
    cache = str(tmp_path / "inductor")
    two = _run(2, cache)
    assert two["misses"] > 0 and two["hits"] == 0  # fresh cache: compiled here
    one = _run(1, cache)
    # the 2-thread kernels were not loaded: compiled for 1 thread
    assert one["hits"] == 0 and one["misses"] > 0
    again = _run(1, cache)
    assert again["hits"] > 0 and again["misses"] == 0  # and the cache still serves runs of the same count
