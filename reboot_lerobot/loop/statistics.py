"""Statistics of an experiment's arms x seeds: steps to a threshold, speed-ups, whether a difference holds.

Pure numpy. The conventions every report states:
- **first crossing**: the first evaluation at or past the threshold; **sustained crossing**: the first
  evaluation from which the run stays at or past it to its last evaluation (one noisy evaluation does not make
  it);
- a run that never crosses is counted at its last evaluation (the budget, for a run that went the whole way)
  and flagged **censored**: its true crossing lies beyond. A ratio is then a lower bound when only the
  baseline has such runs, and no bound when our arm has;
- **paired**: both arms share their seeds; the bootstrap draws seed indices once for both arms (all n^n
  resamples up to `EXACT_BOOTSTRAP_SEEDS` seeds), and the test flips the sign of each seed's difference (all
  2^n patterns);
- **resolved**: the paired 95 % interval excludes the null (1 for a ratio, 0 for a difference) or the paired
  test gives p < 0.05; which of the two is said. A censored run that could reverse the direction leaves it
  unresolved.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from reboot_lerobot.learner.metrics import LOWER_IS_BETTER, reaches, steps_to_threshold

ALPHA = 0.05
CROSSINGS = ("first", "sustained")
EXACT_BOOTSTRAP_SEEDS = 6  # 6^6 = 46656 resamples; more seeds: `resamples` random ones
EXACT_TEST_SEEDS = 20  # 2^20 sign patterns; more seeds: random ones

Rows = Sequence[Mapping[str, float]]


def first_crossing(rows: Rows, threshold: float, metric: str = "success_rate",
                   key: str = "env_steps") -> float | None:
    """The first evaluation at or past `threshold` (None: none is)."""
    return steps_to_threshold(rows, threshold, metric, key)


def sustained_crossing(rows: Rows, threshold: float, metric: str = "success_rate",
                       key: str = "env_steps") -> float | None:
    """The first evaluation from which every later one of the run is at or past `threshold` (None: the last
    one is not). NaN never reaches."""
    at = None
    for r in rows:
        if reaches(r[metric], threshold, metric):
            at = r[key] if at is None else at
        else:
            at = None
    return at


_CROSSING = {"first": first_crossing, "sustained": sustained_crossing}


def split_seeds(rows: Rows) -> dict[int, list[Mapping[str, float]]]:
    """An arm's rows per seed (by the `seed` column), seeds in order, each seed's rows as given."""
    by_seed: dict[int, list[Mapping[str, float]]] = {}
    for r in rows:
        by_seed.setdefault(int(r["seed"]), []).append(r)
    return dict(sorted(by_seed.items()))


def _summary(steps: dict[int, float | None]) -> dict:
    reached = [v for v in steps.values() if v is not None]
    return {"steps_to_threshold": steps,
            "mean": float(np.mean(reached)) if reached else None,
            "std": float(np.std(reached)) if len(reached) > 1 else (0.0 if reached else None),
            "reached": f"{len(reached)}/{len(steps)}"}


def threshold_table(results: Mapping[str, Rows], threshold: float,
                    metric: str = "success_rate") -> dict[str, dict]:
    """Per arm: steps to reach `threshold` of `metric` per seed by first crossing (None = never), their
    mean/std over the seeds that reached it and how many did; the same by sustained crossing under
    `sustained`; the last evaluation's mean value, and each seed's wall-clock and last evaluated step."""
    table = {}
    for name, rows in results.items():
        by_seed = split_seeds(rows)
        first = _summary({s: first_crossing(rs, threshold, metric) for s, rs in by_seed.items()})
        table[name] = {
            **first,
            "sustained": _summary({s: sustained_crossing(rs, threshold, metric)
                                   for s, rs in by_seed.items()}),
            "final_value_mean": float(np.mean([rs[-1][metric] for rs in by_seed.values()])),
            "wall_s": {s: rs[-1]["wall_s"] for s, rs in by_seed.items()},
            "last_env_steps": {s: int(rs[-1]["env_steps"]) for s, rs in by_seed.items()},
        }
    return table


def counted_steps(arm: Mapping, crossing: str, budget: float,
                  prior: float = 0.0) -> dict[int, tuple[float, bool]]:
    """Seed -> (steps counted, censored) for one arm of `threshold_table`: a seed that never crossed counts at
    its run's last evaluation (`budget` where the table has none) and is censored. `prior`: steps added to
    every seed (the prior's own transitions)."""
    steps = arm["steps_to_threshold"] if crossing == "first" else arm["sustained"]["steps_to_threshold"]
    last = arm.get("last_env_steps", {})
    return {s: ((float(last.get(s, budget)) if v is None else float(v)) + prior, v is None)
            for s, v in steps.items()}


def _resamples(n: int, resamples: int, seed: int) -> np.ndarray:
    """Seed indices of the bootstrap, (resamples, n): all n^n draws up to `EXACT_BOOTSTRAP_SEEDS` seeds."""
    if n <= EXACT_BOOTSTRAP_SEEDS:
        return np.indices((n,) * n).reshape(n, -1).T
    return np.random.default_rng(seed).integers(0, n, (resamples, n))


def bootstrap_method(n: int, resamples: int = 10_000) -> str:
    return (f"all {n ** n} paired resamples of {n} seeds" if n <= EXACT_BOOTSTRAP_SEEDS
            else f"{resamples} random paired resamples of {n} seeds")


def paired_bootstrap_ratio(baseline: Sequence[float], ours: Sequence[float], resamples: int = 10_000,
                           seed: int = 0) -> list[float] | None:
    """95 % percentile interval of mean(baseline) / mean(ours), resampling seed indices jointly for both arms
    (`baseline[i]`, `ours[i]` are one seed's). None below 2 seeds."""
    b, o = np.asarray(baseline, float), np.asarray(ours, float)
    if b.shape != o.shape:
        raise ValueError(f"paired arms need one value per seed each: {b.shape} vs {o.shape}")
    if len(b) < 2:
        return None
    idx = _resamples(len(b), resamples, seed)
    lo, hi = np.percentile(b[idx].mean(axis=1) / o[idx].mean(axis=1), [2.5, 97.5])
    return [float(lo), float(hi)]


def paired_bootstrap_mean(differences: Sequence[float], resamples: int = 10_000,
                          seed: int = 0) -> list[float] | None:
    """95 % percentile interval of the mean per-seed difference, seeds resampled (None below 2 seeds)."""
    d = np.asarray(differences, float)
    if len(d) < 2:
        return None
    lo, hi = np.percentile(d[_resamples(len(d), resamples, seed)].mean(axis=1), [2.5, 97.5])
    return [float(lo), float(hi)]


def sign_flip_p(differences: Sequence[float], resamples: int = 100_000, seed: int = 0) -> float | None:
    """Two-sided p of the paired sign-flip permutation test: the share of sign patterns of the per-seed
    differences whose |sum| is at least the observed |sum| (the observed pattern included). Exact (all 2^n
    patterns) up to `EXACT_TEST_SEEDS` seeds. None below 2 seeds."""
    d = np.asarray(differences, float)
    n = len(d)
    if n < 2:
        return None
    if n <= EXACT_TEST_SEEDS:
        signs = 1.0 - 2.0 * ((np.arange(2 ** n)[:, None] >> np.arange(n)) & 1)
    else:
        signs = np.random.default_rng(seed).choice([-1.0, 1.0], (resamples, n))
        signs[0] = 1.0
    observed = abs(float(d.sum()))
    sums = np.abs(signs @ d)
    # ties up to rounding count as at least as extreme (sums of the same numbers in another order)
    return float(np.mean(sums >= observed - 1e-9 * max(1.0, float(np.abs(d).sum()))))


def smallest_p(n: int) -> float:
    """The smallest p the exact sign-flip test can give with n seeds: the observed pattern and its mirror."""
    return 2.0 / 2 ** n


def resolution(ci: Sequence[float] | None, p: float | None, null: float, interval: str,
               unsafe: str | None = None) -> dict:
    """Whether an effect is resolved: the paired interval (`interval`, as written) excludes `null`, or
    p < ALPHA. `unsafe`: why a censored run could reverse the effect's direction (then it is not resolved)."""
    by_ci = ci is not None and (ci[0] > null or ci[1] < null)
    by_p = p is not None and p < ALPHA
    said_ci = ("no paired interval (fewer than 2 shared seeds)" if ci is None else
               f"the paired interval {interval} {'excludes' if by_ci else 'includes'} {null:g}")
    said_p = "no paired test" if p is None else f"the paired test gives p = {p:.3g}"
    by = "interval and test" if by_ci and by_p else "interval" if by_ci else "test" if by_p else None
    if by is None:
        return {"resolved": False, "resolved_by": None, "censored_could_reverse": False,
                "why": f"not resolved: {said_ci} and {said_p}"}
    if unsafe:
        return {"resolved": False, "resolved_by": None, "censored_could_reverse": True,
                "would_resolve_by": by, "why": f"not resolved: {said_ci} and {said_p}, but {unsafe}"}
    how = {"interval and test": "the paired interval and the paired test", "interval": "the paired interval",
           "test": "the paired test"}[by]
    return {"resolved": True, "resolved_by": by, "censored_could_reverse": False,
            "why": f"resolved by {how}: {said_ci}, {said_p}"}


def speedup(table: Mapping[str, Mapping], ours: str, baseline: str, budget: float, crossing: str = "first",
            prior_steps: Mapping[str, float] | None = None) -> dict:
    """Baseline steps / ours steps to the threshold: the ratio of the arms' mean steps over their seeds, the
    per-seed ratios, the paired 95 % bootstrap interval and the paired sign-flip p over the shared seeds, and
    whether it is resolved (`resolution`).

    `crossing`: "first" or "sustained". `prior_steps`: arm -> its prior's transitions, added to each of its
    seeds' steps (None: the arms' own steps only). A censored seed (never crossed) counts at its run's last
    evaluation: with misses in the baseline alone the value is a lower bound (`bound: "lower"`); with misses
    in our arm it is no bound (`bound: "none"`: counted too fast, the true ratio may be higher or lower). When
    our arm never reaches the threshold there is no speed-up to report (`value: None`).
    """
    if crossing not in CROSSINGS:
        raise ValueError(f"crossing={crossing!r}: choose one of {CROSSINGS}")
    prior = {ours: 0.0, baseline: 0.0, **{k: float(v) for k, v in (prior_steps or {}).items()}}
    mine = counted_steps(table[ours], crossing, budget, prior[ours])
    base = counted_steps(table[baseline], crossing, budget, prior[baseline])
    head = {"crossing": crossing, "with_prior_steps": prior_steps is not None,
            "prior_steps": {ours: prior[ours], baseline: prior[baseline]}}
    if all(censored for _, censored in mine.values()):
        return {**head, "value": None, "lower_bound": False, "bound": "none", "resolved": False,
                "resolved_by": None, "why": f"{ours} never reached the threshold"}
    ours_missed, base_missed = (any(c for _, c in v.values()) for v in (mine, base))
    bound = "none" if ours_missed else "lower" if base_missed else "exact"
    value = float(np.mean([s for s, _ in base.values()]) / np.mean([s for s, _ in mine.values()]))
    seeds = sorted(set(mine) & set(base))
    b = np.array([base[s][0] for s in seeds])
    o = np.array([mine[s][0] for s in seeds])
    ci = paired_bootstrap_ratio(b, o)
    p = sign_flip_p(b - o)
    interval = "-" if ci is None else f"{ci[0]:.2f}-{ci[1]:.2f}x"
    unsafe = None
    # a censored seed counts sooner than its true crossing: it can reverse a direction it pulls toward
    if value > 1 and ours_missed:
        unsafe = (f"{ours} missed on some seed (counted at its last evaluation, sooner than it would "
                  f"cross): the true ratio is lower and may fall to 1")
    elif value < 1 and base_missed:
        unsafe = (f"{baseline} missed on some seed (counted at its last evaluation, sooner than it would "
                  f"cross): the true ratio is higher and may reach 1")
    return {**head, "value": value, "lower_bound": bound == "lower", "bound": bound, "ci95": ci,
            "bootstrap": bootstrap_method(len(seeds)), "p": p, "smallest_p": smallest_p(len(seeds)),
            "paired_seeds": seeds, "mean_difference_steps": float(np.mean(b - o)) if seeds else None,
            "per_seed": {s: {ours: mine[s][0], f"{ours}_censored": mine[s][1],
                             baseline: base[s][0], f"{baseline}_censored": base[s][1],
                             "ratio": base[s][0] / mine[s][0]} for s in seeds},
            **resolution(ci, p, 1.0, interval, unsafe)}


def comparison(table: Mapping[str, Mapping], ours: str, baseline: str, budget: float,
               prior_steps: Mapping[str, float] | None = None) -> dict[str, dict]:
    """`speedup` by first and by sustained crossing, each without and (where the priors' sizes are given) with
    the prior's own steps: {crossing: {"without_prior": ..., "with_prior": ... or None}}."""
    return {c: {"without_prior": speedup(table, ours, baseline, budget, c),
                "with_prior": (None if prior_steps is None
                               else speedup(table, ours, baseline, budget, c, prior_steps))}
            for c in CROSSINGS}


def angle_comparison(results: Mapping[str, Rows], ours: str = "buffer_init", base: str = "scratch",
                     note: str = "", one_seed_hint: str = "run two or more seeds per arm") -> dict:
    """Mean final goal angle over all evaluations of each run (deg), per seed; the arms' difference against
    the spread between seeds, and what it means in words (a comparison that needs no threshold crossed)."""
    return mean_over_run_comparison(results, ours, base, "final_angle_deg", note, one_seed_hint)


# metric -> (what the mean over a run is, its unit, how the better arm's lead reads)
_MEAN_METRICS = {
    "final_angle_deg": ("mean final goal angle over all evaluations (deg, lower is better)", "deg",
                        "keeps the object {:.1f} deg closer to the goal on average over the run"),
    "eval_return": ("mean evaluation return over all evaluations (higher is better)", "",
                    "earns {:.1f} more return per evaluation on average over the run"),
}


def mean_over_run_comparison(results: Mapping[str, Rows], ours: str, base: str, metric: str,
                             note: str = "", one_seed_hint: str = "run two or more seeds per arm") -> dict:
    """Each run's `metric` averaged over all its evaluations, per seed; the arms' difference against the
    spread between seeds, and, over the shared seeds, the paired difference with its bootstrap interval and
    sign-flip p (`resolution`), and what it means in words. Unlike steps to a threshold it needs no crossing,
    so it resolves arms whose runs end near the threshold or never reach it."""
    what, unit, lead = _MEAN_METRICS[metric]
    lower_is_better = metric in LOWER_IS_BETTER
    per_seed = {}
    for name in (ours, base):
        by_seed: dict[int, list[float]] = {}
        for r in results[name]:
            by_seed.setdefault(int(r["seed"]), []).append(float(r[metric]))
        per_seed[name] = {s: round(float(np.nanmean(v)), 2) for s, v in sorted(by_seed.items())}
    stats = {name: (float(np.mean(list(v.values()))), float(np.std(list(v.values()))))
             for name, v in per_seed.items()}
    (m_ours, s_ours), (m_base, s_base) = stats[ours], stats[base]
    diff = (m_base - m_ours) if lower_is_better else (m_ours - m_base)  # > 0: ours is better
    spread = max(s_ours, s_base)
    said = {ours: ours.replace("_", " "), base: base.replace("_", " ")}
    u = f" {unit}" if unit else ""
    if min(len(v) for v in per_seed.values()) < 2:
        words = (f"{said[ours]} and {said[base]} differ by {diff:+.1f}{u} with one seed per arm: no seed "
                 f"spread to judge the difference against ({one_seed_hint})")
    elif abs(diff) <= spread:
        words = (f"{said[ours]} and {said[base]} differ by {diff:+.1f}{u}, within the seed spread "
                 f"({spread:.1f}{u}): at this scale the runs cannot tell the arms apart")
    else:
        better = said[ours] if diff > 0 else said[base]
        words = (f"{better} {lead.format(abs(diff))}, more than the seed spread ({spread:.1f}{u})"
                 + (f"; {note}" if note else ""))
    key = f"{base}_minus_{ours}" if lower_is_better else f"{ours}_minus_{base}"
    out = {"metric": what, "per_seed": per_seed,
           "mean": {ours: round(m_ours, 2), base: round(m_base, 2)},
           "std": {ours: round(s_ours, 2), base: round(s_base, 2)},
           key: round(diff, 2), "in_words": words}
    seeds = sorted(set(per_seed[ours]) & set(per_seed[base]))
    # the same seeds in both arms: the per-seed differences, free of the spread between seeds
    if len(seeds) >= 2:
        d = np.array([per_seed[ours][k] - per_seed[base][k] for k in seeds]) * (-1 if lower_is_better else 1)
        se = float(d.std(ddof=1) / np.sqrt(len(d)))
        ci, p = paired_bootstrap_mean(d), sign_flip_p(d)
        res = resolution(ci, p, 0.0, f"{ci[0]:+.1f} to {ci[1]:+.1f}{u}")
        out["paired"] = {"seeds": seeds, "mean_difference": round(float(d.mean()), 2),
                         "standard_error": round(se, 2), "ci95": [round(ci[0], 2), round(ci[1], 2)],
                         "bootstrap": bootstrap_method(len(d)), "p": round(p, 4),
                         "smallest_p": smallest_p(len(d)), **res}
        out["in_words"] += (f"; seed by seed the difference is {float(d.mean()):+.1f}{u} (positive: "
                            f"{said[ours]} better; standard error {se:.1f}{u}) over {len(d)} shared seeds: "
                            f"{res['why']}")
    return out
