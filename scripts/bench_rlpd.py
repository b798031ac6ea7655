"""Benchmark: the RLPD learner at this CPU's limit, LeRobot 0.6.1's SAC beside it, and how runs share the cores.

In one run (about 4-5 minutes with the defaults):
1. single-run updates/s, timing interleaved update by update in one process (ours float32 eager, ours in the
   fastest setting `compile=True` + `bf16_matmul=True`, LeRobot, ours, ...) so that load from other jobs on
   shared cores hits all alike; each round alternates for `--seconds`, the figure is the median over rounds.
   An "update" is one `update()` of each implementation at UTD 4: four critic steps of batch 256 (half prior,
   half online), one actor and one temperature step, batch sampling included. LeRobot runs its fastest path
   (synchronous iterator, no prefetch, DrQ without torch.compile), 10 critics with 2 subsampled;
2. the roofline: `torch.bmm` GFLOP/s of one 10 x (256 x 256) @ (256 x 256) batched GEMM in float32 and
   bfloat16, and the updates/s the critic/actor GEMMs alone would allow at that rate;
3. the experiment schedules: aggregate environment steps/s of the state-based in-hand experiment's loop (one
   sim step + one update per step, `reboot_lerobot.loop.schedule`) as one run with every core vs one 1-thread
   run per core side by side, each in fresh processes that start timing together after compiling.

    python scripts/bench_rlpd.py [--seconds 8] [--rounds 3] [--threads <cores>] [--cams 0 1 2] [--variants 1]
                                 [--omp_passive] [--schedule_seconds 20]

Prints one table, then one JSON line (the summary). It times float32 eager and the fastest setting;
`--variants 1` adds float32 compiled (the numerics a CPU without bf16 instructions chooses,
`reboot_lerobot.loop.numerics`) and bf16 eager.
"""  # noqa: E501

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import subprocess
import sys
import time

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("WANDB_MODE", "disabled")
if "--omp_passive" in sys.argv:  # OpenMP reads its wait policy once, when torch loads
    os.environ["OMP_WAIT_POLICY"] = "PASSIVE"

import numpy as np  # noqa: E402
import torch  # noqa: E402
from lerobot.configs.types import FeatureType, PolicyFeature  # noqa: E402
from lerobot_policy_rlpd import RLPDConfig, RLPDPolicy  # noqa: E402

import reboot_lerobot  # noqa: E402,F401
from reboot_lerobot.learner.buffer import MixedSampler, ReplayBuffer  # noqa: E402
from reboot_lerobot.learner.machine_tuning import tune_for_training  # noqa: E402
from reboot_lerobot.learner.rlpd import RLPDLearner  # noqa: E402
from reboot_lerobot.loop import schedule  # noqa: E402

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
            obs[f"observation.images.cam{c}"] = rng.integers(
                0, 256, (EP_LEN + 1, 3, IMG, IMG), dtype=np.uint8
            )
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
        pcfg = GaussianActorConfig(
            device="cpu",
            input_features=feats,
            output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(ACT,))},
            vision_encoder_name=None,
            freeze_vision_encoder=False,
            shared_encoder=True,
        )
        policy = GaussianActorPolicy(pcfg)
        self.algo = make_algorithm(
            SACAlgorithmConfig(policy_config=pcfg, num_critics=10, num_subsample_critics=2, utd_ratio=UTD),
            policy,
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
                    buf.add(
                        state=st,
                        action=torch.from_numpy(e["actions"][t])[None],
                        reward=float(e["rewards"][t]),
                        next_state=nx,
                        done=bool(e["truncated"][t]),
                        truncated=bool(e["truncated"][t]),
                    )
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


def bmm_gflops(dtype: torch.dtype, seconds: float = 1.0) -> float:
    """Rate of the critic's hidden-layer GEMM shape: 10 members x (256 x 256) @ (256 x 256)."""
    x, w = (torch.randn(10, BATCH, 256).to(dtype) for _ in range(2))
    for _ in range(5):
        torch.bmm(x, w)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        torch.bmm(x, w)
        n += 1
    return 2 * 10 * BATCH * 256 * 256 * n / (time.perf_counter() - t0) / 1e9


def gemm_flops_per_update(obs_dim: int = STATE, act: int = ACT, hidden: int = 256, members: int = 10,
                          target_members: int = 2) -> float:
    """Matrix-product FLOPs of one state-only update (4 critic steps + actor step); backward = 2x forward
    except the input gradients nobody needs (critic layer 1 in the critic step, weights in the actor step)."""
    d = obs_dim + act
    member = 2 * BATCH * (d * hidden + hidden * hidden + hidden)
    actor = 2 * BATCH * (obs_dim * hidden + hidden * hidden + hidden * 2 * act)
    critic_step = members * (3 * member - 2 * BATCH * d * hidden) + target_members * member + actor
    actor_step = 3 * actor + members * 2 * member
    return UTD * critic_step + actor_step


def setting_name(compile_: bool, bf16: bool) -> str:
    return ("compiled" if compile_ else "eager") + (" bf16" if bf16 else " float32")


def bench(cams: int, args: argparse.Namespace) -> dict[str, float]:
    impls = {"lerobot": LeRobotSAC(cams), "ours_fp32_eager": Ours(cams, False)}
    # (name, compile, bf16)
    fastest = cams == 0 or args.compile_cams
    settings = [("ours_fastest", True, True)] if fastest else [("ours_bf16_eager", False, True)]
    if args.variants:
        settings += [("ours_fp32_compiled", True, False), ("ours_bf16_eager", False, True)]
    for name, compile_, bf16 in dict.fromkeys(settings):
        t0 = time.perf_counter()
        impls[name] = Ours(cams, compile_, bf16=bf16)
        impls[name].step()
        print(f"  [{cams} cam] {name} ({setting_name(compile_, bf16)}) first update "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
    for impl in impls.values():  # warm-up
        impl.step()
    rates: dict[str, list[float]] = {k: [] for k in impls}
    for r in range(args.rounds):
        for name, value in interleaved_rates(impls, args.seconds).items():
            rates[name].append(value)
        print(
            f"  [{cams} cam] round {r}: " + ", ".join(f"{k} {v[-1]:.2f}/s" for k, v in rates.items()),
            flush=True,
        )
    out = {k: statistics.median(v) for k, v in rates.items()}
    if cams == 1:
        raw = STATE * 4 + 3 * IMG * IMG  # one observation, images uint8
        ours = impls["ours_fp32_eager"].online
        out["ours_bytes_per_transition"] = ours.nbytes / ours.capacity
        out["raw_obs_bytes"] = raw
        lr = impls["lerobot"].buffers[0]
        out["lerobot_bytes_per_transition"] = (
            sum(
                t.numel() * t.element_size()
                for t in [*lr.states.values(), lr.actions, lr.rewards, lr.dones, lr.truncateds]
            )
            / N_TRANSITIONS
        )
    return out


def table(rows: list[tuple[str, str]]) -> str:
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"| {k:<{width}} | {v} |" for k, v in rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="wall time of one interleaved round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument(
        "--threads", type=int, default=os.cpu_count() or 1, help="torch threads of the single run"
    )
    parser.add_argument("--variants", type=int, default=0,
                        help="also time float32 compiled and bf16 eager")
    parser.add_argument(
        "--compile_cams", type=int, default=0, help="compile the camera runs too (slow warm-up)"
    )
    parser.add_argument("--cams", type=int, nargs="*", default=[0])
    parser.add_argument("--omp_passive", action="store_true",
                        help="single run with OMP_WAIT_POLICY=PASSIVE (for cores other jobs keep busy)")
    parser.add_argument(
        "--schedule_seconds", type=float, default=20.0, help="timed seconds per schedule; 0 skips"
    )
    parser.add_argument(
        "--schedule_compile", type=int, default=1, help="schedules with the experiments' compile"
    )
    parser.add_argument("--schedule_bf16", type=int, default=1, help="schedules with the experiments' bf16")
    args = parser.parse_args()
    tune_for_training(args.threads, "cpu", compiled=True)  # as the entry points tune a training process
    load_before = load()
    print(
        f"load before: {load_before}; torch {torch.__version__}, threads {torch.get_num_threads()}",
        flush=True,
    )
    results = {}
    for cams in args.cams:
        results[cams] = bench(cams, args)
        print(f"{cams} cam: " + json.dumps({k: round(v, 3) for k, v in results[cams].items()}), flush=True)
    summary: dict[str, float | str] = {
        "threads": args.threads,
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", ""),
    }
    rows: list[tuple[str, str]] = []
    for cams, r in results.items():
        for name, value in r.items():
            if name.startswith(("ours_fp32", "ours_bf16", "ours_fastest", "lerobot")) and "bytes" not in name:
                ratio = "" if name == "lerobot" else f" ({value / r['lerobot']:.2f}x LeRobot)"
                rows.append((f"{cams} cam, {name} updates/s", f"{value:.2f}{ratio}"))
                summary[f"{name}_{cams}cam"] = value
                if name != "lerobot":
                    summary[f"ratio_{name}_{cams}cam"] = value / r["lerobot"]
    if 1 in results:
        summary["bytes_per_transition_ratio"] = (
            results[1]["ours_bytes_per_transition"] / results[1]["raw_obs_bytes"]
        )
        rows.append(("1 cam, replay bytes / raw obs bytes", f"{summary['bytes_per_transition_ratio']:.2f}"))
    flops = gemm_flops_per_update()
    for dtype, tag in ((torch.float32, "fp32"), (torch.bfloat16, "bf16")):
        rate = bmm_gflops(dtype)
        summary[f"bmm_gflops_{tag}"], summary[f"gemm_bound_updates_{tag}"] = rate, rate * 1e9 / flops
        rows.append(
            (f"torch.bmm {tag} GFLOP/s (GEMM-only bound)", f"{rate:.0f} ({rate * 1e9 / flops:.1f} updates/s)")
        )
    if args.schedule_seconds > 0:
        c, b = bool(args.schedule_compile), bool(args.schedule_bf16)
        print(f"schedules ({setting_name(c, b)}), {args.schedule_seconds:g} s timed each ...", flush=True)
        rates = schedule.measure_schedules(args.schedule_seconds, c, b)
        for name, value in rates.items():
            jobs, threads, passive = schedule.parse_name(name)
            wait = ", OMP passive" if passive else ""
            rows.append(
                (
                    f"experiment env steps/s, {jobs} run(s) x {threads} thread(s){wait} "
                    f"({setting_name(c, b)})",
                    f"{value:.2f}",
                )
            )
            summary[f"env_steps_per_s_{name}"] = value
        summary["best_schedule"] = max(rates, key=rates.get)
    load_after = load()
    print(f"\nload before: {load_before}\nload after:  {load_after}")
    print(table([("measurement", "value"), ("---", "---"), *rows]))
    summary["load_before"], summary["load_after"] = load_before.split("load average:")[-1].strip(), \
        load_after.split("load average:")[-1].strip()
    print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in summary.items()}))


if __name__ == "__main__":
    main()
