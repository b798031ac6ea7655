"""Benchmark: our RLPD learner vs LeRobot 0.6.1's SAC (10 critics, 2 subsampled) on the same synthetic data.

One process, timing interleaved update by update (ours, LeRobot, ours, ...) so that the load from other jobs on
shared cores hits both alike; each round alternates for `--seconds`, the figure is the median over rounds. An "update" is one `update()` call of each implementation at UTD 4: four critic steps of
batch 256 (half prior/offline, half online), one actor step and one temperature step, batch sampling included.
LeRobot runs its fastest path here (synchronous iterator, no background prefetch, DrQ without torch.compile).
Also reports the replay bytes stored per transition against the raw uint8 bytes of one observation.

    python scripts/bench_rlpd.py [--seconds 6] [--rounds 3] [--threads 1] [--compile 1]

The last line is the JSON summary; ratios are ours / LeRobot: `ratio_*` uses our default numerics (float32)
with torch.compile where --compile 1, `*_eager` without it, `*_bf16` eager with the opt-in bfloat16 critic GEMMs.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import subprocess
import time

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("WANDB_MODE", "disabled")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from lerobot.configs.types import FeatureType, PolicyFeature  # noqa: E402
from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy  # noqa: E402

import reboot_lerobot  # noqa: E402,F401
from reboot_lerobot.learner.buffer import MixedSampler, ReplayBuffer  # noqa: E402
from reboot_lerobot.learner.rlpd import RLPDLearner  # noqa: E402

STATE, ACT, BATCH, UTD, IMG = 40, 16, 256, 4, 64
N_TRANSITIONS, EP_LEN = 2000, 100


def features(cams: int) -> dict[str, PolicyFeature]:
    f = {"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(STATE,))}
    for c in range(cams):
        f[f"observation.images.cam{c}"] = PolicyFeature(type=FeatureType.VISUAL, shape=(3, IMG, IMG))
    return f


def synthetic_episodes(cams: int, seed: int) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(N_TRANSITIONS // EP_LEN):
        obs = {"observation.state": rng.normal(size=(EP_LEN + 1, STATE)).astype(np.float32)}
        for c in range(cams):
            obs[f"observation.images.cam{c}"] = rng.integers(0, 256, (EP_LEN + 1, 3, IMG, IMG), dtype=np.uint8)
        eps.append({
            "obs": obs,
            "actions": rng.uniform(-1, 1, (EP_LEN, ACT)).astype(np.float32),
            "rewards": rng.normal(size=EP_LEN).astype(np.float32),
            "terminated": np.zeros(EP_LEN, bool),
            "truncated": np.arange(EP_LEN) == EP_LEN - 1,
        })
    return eps


class Ours:
    def __init__(self, cams: int, compile_: bool, bf16: bool = False):
        feats = features(cams)
        cfg = RLPDConfig(input_features=feats,
                         output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(ACT,))},
                         num_critics=10, num_min_qs=2, utd_ratio=UTD, batch_size=BATCH, compile=compile_,
                         bf16_matmul=bf16)
        self.learner = RLPDLearner(RLPDPolicy(cfg), seed=0)
        bufs = []
        for seed in (0, 1):
            buf = ReplayBuffer.from_features(N_TRANSITIONS, feats, ACT)
            for e in synthetic_episodes(cams, seed):
                buf.add_episode(e["obs"], e["actions"], e["rewards"], e["terminated"], e["truncated"])
            bufs.append(buf)
        self.online, self.prior = bufs
        self.sampler = MixedSampler(self.online, self.prior, 0.5)
        self.rng = np.random.default_rng(0)

    def step(self) -> None:
        self.learner.update(self.sampler.sample(BATCH * UTD, self.rng, minibatches=UTD))


class LeRobotSAC:
    def __init__(self, cams: int):
        from lerobot.policies.gaussian_actor.configuration_gaussian_actor import GaussianActorConfig
        from lerobot.policies.gaussian_actor.modeling_gaussian_actor import GaussianActorPolicy
        from lerobot.rl.algorithms.factory import make_algorithm
        from lerobot.rl.algorithms.sac import SACAlgorithmConfig
        from lerobot.rl.buffer import ReplayBuffer as LRBuffer
        from lerobot.rl.buffer import random_shift
        from lerobot.rl.data_sources import OnlineOfflineMixer

        feats = features(cams)
        pcfg = GaussianActorConfig(device="cpu", input_features=feats,
                                   output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(ACT,))},
                                   vision_encoder_name=None, freeze_vision_encoder=False, shared_encoder=True)
        policy = GaussianActorPolicy(pcfg)
        self.algo = make_algorithm(
            SACAlgorithmConfig(policy_config=pcfg, num_critics=10, num_subsample_critics=2, utd_ratio=UTD), policy
        )
        self.algo.make_optimizers_and_scheduler()
        bufs = []
        for seed in (0, 1):
            buf = LRBuffer(capacity=N_TRANSITIONS, device="cpu", state_keys=list(feats), optimize_memory=True,
                           image_augmentation_function=functools.partial(random_shift, pad=4))
            for e in synthetic_episodes(cams, seed):
                for t in range(EP_LEN):
                    st = {k: _lr_frame(v[t]) for k, v in e["obs"].items()}
                    nx = {k: _lr_frame(v[t + 1]) for k, v in e["obs"].items()}
                    buf.add(state=st, action=torch.from_numpy(e["actions"][t])[None], reward=float(e["rewards"][t]),
                            next_state=nx, done=bool(e["truncated"][t]), truncated=bool(e["truncated"][t]))
            bufs.append(buf)
        self.buffers = bufs
        mixer = OnlineOfflineMixer(online_buffer=bufs[0], offline_buffer=bufs[1], online_ratio=0.5)
        self.iterator = mixer.get_iterator(batch_size=BATCH, async_prefetch=False)

    def step(self) -> None:
        self.algo.update(self.iterator)


def _lr_frame(v: np.ndarray) -> torch.Tensor:
    t = torch.from_numpy(v)[None]
    return t.float() / 255.0 if t.dtype == torch.uint8 else t


def interleaved_rates(impls: dict, seconds: float) -> dict[str, float]:
    """Updates/s of each implementation, alternating single updates (a, b, c, a, b, c, ...) for `seconds` of
    total wall time, so that load changes on the shared cores fall on all implementations alike."""
    spent = {k: 0.0 for k in impls}
    count = {k: 0 for k in impls}
    t_end = time.perf_counter() + seconds
    while time.perf_counter() < t_end or min(count.values()) < 2:
        for name, impl in impls.items():
            t0 = time.perf_counter()
            impl.step()
            spent[name] += time.perf_counter() - t0
            count[name] += 1
    return {k: count[k] / spent[k] for k in impls}


def load() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def bench(cams: int, args: argparse.Namespace) -> dict[str, float]:
    impls = {"ours": Ours(cams, False), "lerobot": LeRobotSAC(cams)}
    if args.bf16:
        impls["ours_bf16"] = Ours(cams, False, bf16=True)
    if args.compile and (cams == 0 or args.compile_cams):
        t0 = time.perf_counter()
        impls["ours_compiled"] = Ours(cams, True)
        impls["ours_compiled"].step()  # compile
        if args.bf16:
            impls["ours_compiled_bf16"] = Ours(cams, True, bf16=True)
            impls["ours_compiled_bf16"].step()
        print(f"  [{cams} cam] torch.compile warm-up {time.perf_counter() - t0:.1f} s", flush=True)
    for impl in impls.values():  # warm-up
        impl.step()
    rates: dict[str, list[float]] = {k: [] for k in impls}
    for r in range(args.rounds):
        for name, value in interleaved_rates(impls, args.seconds).items():
            rates[name].append(value)
        print(f"  [{cams} cam] round {r}: " + ", ".join(f"{k} {v[-1]:.2f}/s" for k, v in rates.items()), flush=True)
    out = {k: statistics.median(v) for k, v in rates.items()}
    if cams == 1:
        raw = STATE * 4 + 3 * IMG * IMG  # one observation, images uint8
        ours = impls["ours"].online
        out["ours_bytes_per_transition"] = ours.nbytes / ours.capacity
        out["raw_obs_bytes"] = raw
        lr = impls["lerobot"].buffers[0]
        out["lerobot_bytes_per_transition"] = sum(
            t.numel() * t.element_size() for t in [*lr.states.values(), lr.actions, lr.rewards, lr.dones, lr.truncateds]
        ) / N_TRANSITIONS
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="wall time of one interleaved round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch threads for both (1: busy shared cores)")
    parser.add_argument("--compile", type=int, default=1, help="also time ours with torch.compile")
    parser.add_argument("--compile_cams", type=int, default=0, help="compile the camera runs too (slow warm-up)")
    parser.add_argument("--bf16", type=int, default=1, help="also time ours with bfloat16 critic GEMMs (opt-in)")
    parser.add_argument("--cams", type=int, nargs="*", default=[0, 1, 2])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"load before: {load()}; torch {torch.__version__}, threads {torch.get_num_threads()}", flush=True)
    results = {}
    for cams in args.cams:
        results[cams] = bench(cams, args)
        print(f"{cams} cam: " + json.dumps({k: round(v, 3) for k, v in results[cams].items()}), flush=True)
    print(f"load after: {load()}", flush=True)

    def best(r: dict[str, float]) -> float:
        return r.get("ours_compiled", r["ours"])

    summary: dict[str, float] = {}
    if 0 in results:
        summary.update(ours_state=best(results[0]), lerobot_state=results[0]["lerobot"],
                       ratio_state=best(results[0]) / results[0]["lerobot"],
                       ours_state_eager=results[0]["ours"],
                       ratio_state_eager=results[0]["ours"] / results[0]["lerobot"])
        for variant in ("bf16", "compiled_bf16"):
            if f"ours_{variant}" in results[0]:
                summary[f"ratio_state_{variant}"] = results[0][f"ours_{variant}"] / results[0]["lerobot"]
    for cams, name in ((1, "1cam"), (2, "2cam")):
        if cams in results:
            summary[f"ratio_{name}"] = best(results[cams]) / results[cams]["lerobot"]
            summary[f"ratio_{name}_eager"] = results[cams]["ours"] / results[cams]["lerobot"]
            if "ours_bf16" in results[cams]:
                summary[f"ratio_{name}_bf16"] = results[cams]["ours_bf16"] / results[cams]["lerobot"]
    if 1 in results:
        summary["bytes_per_transition_ratio"] = results[1]["ours_bytes_per_transition"] / results[1]["raw_obs_bytes"]
        summary["lerobot_bytes_per_transition_ratio"] = (
            results[1]["lerobot_bytes_per_transition"] / results[1]["raw_obs_bytes"]
        )
    print(json.dumps({k: round(v, 3) for k, v in summary.items()}))


if __name__ == "__main__":
    main()
