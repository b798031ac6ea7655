"""An experiment's report: curves PNG, results.json, results.md and environment.json in one folder.

The statistics are `reboot_lerobot.loop.statistics`'; this module only writes them: steps to the threshold by
first and sustained crossing side by side, each comparison's ratio with its paired interval and paired p and
whether it is resolved (and by which), without and with the prior's own steps, and every run trained for the
compared seeds, replaced ones marked with why.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

from reboot_lerobot.learner.metrics import LOWER_IS_BETTER, plot_curves
from reboot_lerobot.loop.statistics import (
    ALPHA,
    CROSSINGS,
    EXACT_BOOTSTRAP_SEEDS,
    angle_comparison,
    comparison,
    first_crossing,
    sustained_crossing,
    threshold_table,
)
from reboot_lerobot.provenance import write_environment

Rows = Sequence[Mapping[str, float]]

STATISTICS = (
    "First crossing: the first evaluation at or past the threshold. Sustained crossing: the first "
    "evaluation from which the run stays at or past it to its last evaluation. A run that never crosses "
    "counts at its last evaluation (the budget for a run that went the whole way) and is censored (*): a "
    "ratio is then a lower bound when only the baseline has such runs, and no bound when our arm has. "
    "Ratio: the baseline's mean steps over ours. Paired 95 % interval: percentile bootstrap drawing seed "
    f"indices jointly for both arms (every resample up to {EXACT_BOOTSTRAP_SEEDS} seeds). Paired p: exact "
    "two-sided sign-flip permutation test of the per-seed step differences; with n seeds it cannot go below "
    f"2/2^n (0.125 with 4 seeds: p < 0.05 needs 6 or more). Resolved: the interval excludes 1 or "
    f"p < {ALPHA:g} (which is said), and no censored run could reverse the direction. With the prior's "
    "steps: each arm's steps plus its prior's transitions.")


def _steps(v: float | None) -> str:
    return "-" if v is None else f"{v:.0f}"


def _per_seed(steps: Mapping[int, float | None]) -> str:
    return ", ".join(f"s{s}: {_steps(v)}" for s, v in steps.items())


def interval_text(ci: Sequence[float] | None) -> str:
    return "-" if ci is None else f"{ci[0]:.2f}-{ci[1]:.2f}x"


def p_text(v: Mapping) -> str:
    if v.get("p") is None:
        return "-"
    return f"{v['p']:.3g} (the smallest possible with {len(v['paired_seeds'])} seeds: {v['smallest_p']:.3g})"


def resolved_text(v: Mapping) -> str:
    if v["value"] is None:
        return "no"
    if v["resolved"]:
        return f"**yes**, by the paired {v['resolved_by']}"
    if v.get("censored_could_reverse"):
        return (f"no: the paired {v['would_resolve_by']} would resolve it, but a censored run could "
                "reverse it")
    return "no"


def speedup_text(v: Mapping) -> str:
    """A speed-up as results.md writes it: '>= ' for a lower bound, its paired interval and p, what a value
    that is no bound means, and whether it is resolved."""
    if v["value"] is None:
        return "n/a (" + v.get("why", "") + ")"
    text = f"{'>= ' if v['lower_bound'] else ''}{v['value']:.2f}x"
    if v.get("ci95") is not None:
        text += (f" (paired 95 % bootstrap interval over seeds {interval_text(v['ci95'])}, "
                 f"paired p = {v['p']:.3g})")
    if v.get("bound") == "none":
        text += (" -- not a bound: our arm missed on some seed, counted at its last evaluation, so the true "
                 "ratio may be higher or lower")
    return text + (f"; {v['why']}" if v.get("why") else "")


def list_runs(results: Mapping[str, Rows], runs: Sequence[Mapping] | None, threshold: float,
              metric: str) -> list[dict]:
    """Every run trained for the compared seeds: the runs in `results` (status "used"), with what `runs`
    says of them (a note, their eval CSV), then the other runs of `runs` (e.g. status "replaced", with
    `why`), whose crossings are computed from their `rows` where given."""
    extra = {(r["arm"], int(r["seed"])): r for r in (runs or []) if r.get("status", "used") == "used"}
    listed = []
    for arm, rows in results.items():
        by_seed: dict[int, list[Mapping[str, float]]] = {}
        for r in rows:
            by_seed.setdefault(int(r["seed"]), []).append(r)
        for seed, rs in sorted(by_seed.items()):
            entry = {**extra.get((arm, seed), {}), "arm": arm, "seed": seed, "status": "used"}
            listed.append(_run_entry(entry, rs, threshold, metric))
    for r in runs or []:
        if r.get("status", "used") != "used":
            listed.append(_run_entry(dict(r), r.get("rows"), threshold, metric))
        elif (r["arm"], int(r["seed"])) not in {(e["arm"], e["seed"]) for e in listed}:
            raise ValueError(f"runs lists {r['arm']} seed {r['seed']} as used, but the results have no such "
                             f"run")
    return listed


def _run_entry(entry: dict, rows: Rows | None, threshold: float, metric: str) -> dict:
    entry.pop("rows", None)
    entry["seed"] = int(entry["seed"])
    if rows:
        entry.update({"last_env_steps": int(rows[-1]["env_steps"]), f"last_{metric}": rows[-1][metric],
                      "first_crossing": first_crossing(rows, threshold, metric),
                      "sustained_crossing": sustained_crossing(rows, threshold, metric)})
    return entry


def _baselines(baselines: Mapping[str, float]) -> str:
    return ", ".join(f"{name} {v:g}" for name, v in baselines.items()) or "not given"


def _markdown(report: dict, metric: str, threshold: float, budget: float) -> list[str]:
    sign = "<=" if metric in LOWER_IS_BETTER else ">="
    prior = report["prior_transitions"]
    priors = ("not given" if prior is None else
              ", ".join(f"{a} {int(v)}" for a, v in prior.items()) or "none")
    lines = [f"# {report['title']}", "",
             f"Threshold: {metric} {sign} {threshold:g}; budget {int(budget)} env steps per run; the prior's "
             f"transitions per arm: {priors}; trivial policies on the same starts (dotted on the curves): "
             f"{_baselines(report['baselines'])}.", "",
             f"| arm | steps to threshold per seed (first crossing) | mean | std | reached | sustained "
             f"crossing per seed | mean | reached | {metric} at the last evaluation |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, row in report["arms"].items():
        sus = row["sustained"]
        lines.append(f"| {name} | {_per_seed(row['steps_to_threshold'])} | {_steps(row['mean'])} | "
                     f"{_steps(row['std'])} | {row['reached']} | {_per_seed(sus['steps_to_threshold'])} | "
                     f"{_steps(sus['mean'])} | {sus['reached']} | {row['final_value_mean']:.2f} |")
    for key, compared in report["comparisons"].items():
        ours, base = key.split(" vs ")
        lines += ["", f"## {key}", "",
                  f"| crossing | steps | ratio {base} / {ours} | bound | paired 95 % interval | paired p "
                  f"| resolved |",
                  "|---|---|---|---|---|---|---|"]
        for crossing in CROSSINGS:
            for which, said in (("without_prior", "the runs' own"), ("with_prior", "with the prior's")):
                v = compared[crossing][which]
                if v is None:
                    lines.append(f"| {crossing} | {said} | prior sizes not given | | | | |")
                    continue
                if which == "with_prior":
                    said += " (" + ", ".join(f"+{int(s)} {a}" for a, s in v["prior_steps"].items() if s) + ")"
                ratio = ("n/a" if v["value"] is None
                         else f"{'>= ' if v['lower_bound'] else ''}{v['value']:.2f}x")
                lines.append(f"| {crossing} | {said} | {ratio} | {v['bound']} | "
                             f"{interval_text(v.get('ci95'))} | {p_text(v)} | {resolved_text(v)} |")
        own = {c: compared[c]["without_prior"] for c in CROSSINGS}
        if own["first"].get("per_seed"):
            lines += ["", "Per seed, the runs' own steps (* never crossed: counted at its last evaluation):",
                      "", f"| seed | {ours} first | {base} first | ratio | {ours} sustained "
                      f"| {base} sustained | ratio |",
                      "|---|---|---|---|---|---|---|"]
            sus = own["sustained"].get("per_seed", {})
            for s, f in own["first"]["per_seed"].items():
                cells = []
                for v in (f, sus.get(s)):
                    if v is None:
                        cells += ["-", "-", "-"]
                        continue
                    cells += [f"{v[ours]:.0f}{'*' if v[f'{ours}_censored'] else ''}",
                              f"{v[base]:.0f}{'*' if v[f'{base}_censored'] else ''}", f"{v['ratio']:.2f}x"]
                lines.append(f"| {s} | " + " | ".join(cells) + " |")
        lines += ["", f"- speed-up {key} (first crossing, the runs' own steps): {speedup_text(own['first'])}",
                  f"- sustained crossing, the runs' own steps: {speedup_text(own['sustained'])}"]
    lines += ["", "## Every run trained for these seeds", "",
              "| arm | seed | status | last evaluation | first crossing | sustained crossing | note |",
              "|---|---|---|---|---|---|---|"]
    arms = report["arms"]
    for r in report["runs"]:
        used = r["status"] == "used"
        arm = arms[r["arm"]] if used else None
        first = arm["steps_to_threshold"].get(r["seed"]) if used else r.get("first_crossing")
        sus = arm["sustained"]["steps_to_threshold"].get(r["seed"]) if used else r.get("sustained_crossing")
        last = arm["last_env_steps"].get(r["seed"]) if used else r.get("last_env_steps")
        known = used or "first_crossing" in r
        note = "; ".join(x for x in (r.get("trained"), r.get("note"),
                                     f"replaced by {r['replaced_by']}" if r.get("replaced_by") else None,
                                     f"why: {r['why']}" if r.get("why") else None) if x)
        status = r["status"] if used else f"**{r['status']}**"
        lines.append(f"| {r['arm']} | {r['seed']} | {status} | {_steps(last) if last is not None else '?'} | "
                     f"{_steps(first) if known else '?'} | {_steps(sus) if known else '?'} | {note} |")
    lines += ["", f"Statistics. {STATISTICS}", "", "![curves](curves.png)"]
    return lines


def write_report(results: Mapping[str, Rows], out: Path, threshold: float, title: str,
                 comparisons: Sequence[tuple[str, str]], budget: float, metric: str = "success_rate",
                 prior_steps: Mapping[str, float] | None = None, runs: Sequence[Mapping] | None = None,
                 baselines: Mapping[str, float] | None = None) -> dict:
    """Curves PNG, results.json, results.md and environment.json next to each other in `out`.

    `comparisons`: (ours, baseline) pairs. `prior_steps`: arm -> its prior's transitions (an arm left out has
    none; None: not given, the with-prior columns say so). `runs`: what is known of the runs besides `results`
    (see `list_runs`): notes on the compared runs and the runs they replaced. `baselines`: what trivial
    policies score on the same starts and horizon (e.g. {"hold": 36.1, "random": 27.9}), drawn on the
    curves."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plot_curves(results, out / "curves.png", metric=metric, threshold=threshold, title=title,
                baselines=baselines)
    table = threshold_table(results, threshold, metric)
    prior = None if prior_steps is None else {a: float(prior_steps.get(a, 0)) for a in results}
    compared = {f"{a} vs {b}": comparison(table, a, b, budget, prior) for a, b in comparisons}
    report = {"title": title, "metric": metric, "threshold": threshold, "budget_env_steps": budget,
              "prior_transitions": prior, "baselines": dict(baselines or {}), "arms": table,
              "speedups": {k: v["first"]["without_prior"] for k, v in compared.items()},
              "comparisons": compared, "runs": list_runs(results, runs, threshold, metric),
              "statistics": STATISTICS}
    (out / "results.json").write_text(json.dumps(report, indent=2))
    write_environment(out)  # the commit, CPU and package versions these results ran on
    (out / "results.md").write_text("\n".join(_markdown(report, metric, threshold, budget)) + "\n")
    return report


def write_success_and_angle_reports(results: Mapping[str, Rows], out: Path, title: str,
                                    comparisons: Sequence[tuple[str, str]], budget: float,
                                    success_threshold: float, angle_threshold: float,
                                    prior_steps: Mapping[str, float] | None = None,
                                    runs: Sequence[Mapping] | None = None,
                                    baselines: Mapping[str, Mapping[str, float]] | None = None,
                                    ) -> dict[str, dict]:
    """The in-hand scripts' two reports: success rate in `out`, mean final goal angle in `<out>_angle`; each
    results.md is printed. `baselines`: per metric, as `write_report`'s. Returns both reports by metric."""
    out = Path(out)
    reports = {}
    angle = out.with_name(out.name + "_angle")
    for folder, metric, threshold in ((out, "success_rate", success_threshold),
                                      (angle, "final_angle_deg", angle_threshold)):
        reports[metric] = write_report(results, folder, threshold, title, comparisons, budget, metric=metric,
                                       prior_steps=prior_steps, runs=runs,
                                       baselines=(baselines or {}).get(metric))
        print((folder / "results.md").read_text(), flush=True)
    compared = {f"{a} vs {b}": angle_comparison(results, a, b) for a, b in comparisons}
    if compared:  # the comparison a scale too small to cross the thresholds can still resolve
        (angle / "angle_comparison.json").write_text(json.dumps(compared, indent=1))
        for name, c in compared.items():
            print(f"{name}: {c['in_words']}", flush=True)
    return reports
