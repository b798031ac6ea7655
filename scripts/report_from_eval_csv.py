#!/usr/bin/env python
"""An experiment's two reports (success rate, mean final goal angle) rebuilt from runs' `eval.csv` files
alone.

For runs that no longer share one output folder: seeds trained on different machines or sessions, or the eval
CSVs committed under docs/results/ after the run folders (checkpoints, replay) are gone. Nothing is trained.

    python scripts/report_from_eval_csv.py --output_dir=outputs/report_30k --budget=30000 \
      --title="Positive control, 30000 steps" \
      --runs='[buffer_init:0=docs/results/positive_control_30k/eval_csv/buffer_init_seed0.csv,
               scratch:0=docs/results/positive_control_30k/eval_csv/scratch_seed0.csv]'

Each entry of `runs` is `<arm>:<seed>=<eval.csv>`. Rows past `budget` (plus `episode_steps`: an evaluation due
at the budget waits for the episode in progress) are left out, and both arms of a seed are cut at the step
where the shorter of the two ends, so that each seed compares the arms over the same steps. A run that ends
before the budget is listed under `coverage` in both results.json (and coverage.json) and in both results.md:
its "never" means "not by its last evaluation", where the speed-up counts it (for the baseline a lower bound,
for our arm no bound), and its seed's mean over the run covers fewer evaluations than the others'.

The statistics (`reboot_lerobot.loop.statistics`): steps to the threshold by first and by sustained
crossing, the paired bootstrap interval and the paired sign-flip p of each, whether each is resolved and by
which, without and with the prior's own steps (`--prior_transitions='{buffer_init: 20000}'`: an arm's prior
size in transitions, an arm left out has none). Every run trained for the seeds is listed: the compared runs,
and those a runs file names (`--runs_file`; by default `replaced_runs.json` or `runs.json` in the folder above
`output_dir`, when there is one):

    {"runs": [{"arm": "scratch", "seed": 2, "status": "replaced", "eval_csv": "<path from the file's folder>",
               "trained": "...", "replaced_by": "...", "why": "<quoted from the README>"},
              {"arm": "scratch", "seed": 1, "status": "used", "note": "..."}]}

A listed run with an `eval_csv` gets its own crossings (its rows up to the budget); a "used" entry adds its
note to the compared run of that arm and seed.
"""

import json
from dataclasses import dataclass, field
from pathlib import Path

import draccus

from reboot_lerobot.loop.harness import eval_rows
from reboot_lerobot.loop.report import write_success_and_angle_reports


@dataclass
class ReportFromCsvConfig:
    runs: list[str] = field(default_factory=list)  # "<arm>:<seed>=<path to eval.csv>"
    output_dir: str = "outputs/report"
    title: str = "Buffer initialisation"
    budget: int = 15_000  # env steps per run the comparison covers
    episode_steps: int = 40
    ours: str = "buffer_init"
    base: str = "scratch"
    threshold: float = 0.3  # success rate
    angle_threshold: float = 25.0  # mean final goal angle (deg)
    # arm -> its prior's size in transitions (an arm left out has none); empty: not given
    prior_transitions: dict[str, int] = field(default_factory=dict)
    # metric -> {policy: value}: trivial policies' scores on the same starts and horizon, drawn on the curves,
    # e.g. '{final_angle_deg: {hold: 36.1, random: 27.9}, success_rate: {hold: 0.05, random: 0.2}}'
    baselines: dict[str, dict[str, float]] = field(default_factory=dict)
    # every run trained for these seeds (see the module's docstring); None: replaced_runs.json or runs.json
    # in the folder above output_dir, where there is one; "": none
    runs_file: str | None = None

    def __post_init__(self) -> None:
        # draccus reads `a: b` as a YAML mapping and hands the str field its repr
        if not isinstance(self.title, str) or (self.title.startswith("{'") and self.title.endswith("}")):
            raise ValueError(
                f"title={self.title!r} is not text: a colon followed by a space makes it a mapping; quote "
                f"it, e.g. --title='\"Positive control: Pose B\"'"
            )

    def parsed_runs(self) -> list[tuple[str, int, Path]]:
        parsed = []
        for entry in self.runs:
            head, sep, path = entry.partition("=")
            arm, colon, seed = head.strip().rpartition(":")
            if not sep or not colon or not arm or not seed.strip().lstrip("-").isdigit():
                raise ValueError(f"runs entry {entry!r}: write it as <arm>:<seed>=<path to eval.csv>")
            csv = Path(path.strip())
            if not csv.is_file():
                raise ValueError(f"runs entry {entry!r}: {csv} is not a file")
            parsed.append((arm, int(seed), csv))
        keys = [(arm, seed) for arm, seed, _ in parsed]
        if len(set(keys)) != len(keys):
            raise ValueError(f"runs lists an (arm, seed) twice: {keys}")
        arms = {arm for arm, _ in keys}
        if not {self.ours, self.base} <= arms:
            raise ValueError(
                f"runs has arms {sorted(arms)}; both ours={self.ours!r} and base={self.base!r} are needed"
            )
        if not set(self.baselines) <= {"success_rate", "final_angle_deg"}:
            raise ValueError(f"baselines names {sorted(self.baselines)}: give success_rate and/or "
                             f"final_angle_deg")
        if not set(self.prior_transitions) <= {self.ours, self.base}:
            raise ValueError(f"prior_transitions names {sorted(self.prior_transitions)}: give the compared "
                             f"arms' ({self.ours}, {self.base})")
        return parsed


def rows_up_to_budget(csv: Path, seed: int, budget: float) -> list[dict[str, float]]:
    rows = eval_rows(csv, seed, budget)
    if not rows:
        raise ValueError(f"{csv}: no evaluation at or before {budget} env steps")
    return rows


def runs_file_of(cfg: ReportFromCsvConfig) -> Path | None:
    if cfg.runs_file is not None:
        if cfg.runs_file and not Path(cfg.runs_file).is_file():
            raise ValueError(f"runs_file={cfg.runs_file!r} is not a file")
        return Path(cfg.runs_file) if cfg.runs_file else None
    folder = Path(cfg.output_dir).parent
    found = [p for p in (folder / "replaced_runs.json", folder / "runs.json") if p.is_file()]
    return found[0] if found else None


def listed_runs(path: Path | None, limit: int, arms: tuple[str, ...]) -> list[dict]:
    """The runs file's entries, each with its rows where it names an eval CSV (a path from the file's folder):
    up to `limit` steps for a run of the compared `arms`, all of them for another (e.g. a prior's source)."""
    if path is None:
        return []
    entries = json.loads(path.read_text())["runs"]
    for e in entries:
        if not {"arm", "seed", "status"} <= set(e) or (e["status"] == "replaced" and not e.get("why")):
            raise ValueError(f"{path}: entry {e} needs arm, seed, status (and why, where replaced)")
        if e.get("eval_csv") and e["status"] != "used":
            up_to = limit if e["arm"] in arms else float("inf")
            e["rows"] = rows_up_to_budget(path.parent / e["eval_csv"], int(e["seed"]), up_to)
    return entries


@draccus.wrap()
def main(cfg: ReportFromCsvConfig) -> None:
    runs = cfg.parsed_runs()  # every entry checked before anything is written
    limit = cfg.budget + cfg.episode_steps
    runs_file = runs_file_of(cfg)
    listed = listed_runs(runs_file, limit, (cfg.ours, cfg.base))
    read = {(arm, seed): (csv, rows_up_to_budget(csv, seed, limit)) for arm, seed, csv in runs}
    # both compared arms of a seed over the same steps: up to where the shorter one ends (+ its episode's
    # slack)
    ends: dict[int, float] = {}
    for (arm, seed), (_, rows) in read.items():
        if arm in (cfg.ours, cfg.base):
            ends[seed] = min(ends.get(seed, float("inf")), rows[-1]["env_steps"])
    results: dict[str, list[dict[str, float]]] = {}
    coverage = []
    for (arm, seed), (csv, rows) in read.items():
        cut = ends.get(seed, float("inf")) + cfg.episode_steps
        rows = [r for r in rows if r["env_steps"] <= cut]
        results.setdefault(arm, []).extend(rows)
        coverage.append(
            {
                "arm": arm,
                "seed": seed,
                "csv": str(csv),
                "last_env_steps": int(rows[-1]["env_steps"]),
                "evaluations": len(rows),
                "short_of_budget": rows[-1]["env_steps"] < cfg.budget,
            }
        )
    out = Path(cfg.output_dir)
    notes = {(e["arm"], int(e["seed"])): e for e in listed if e["status"] == "used"}
    compared = [{**notes.get((c["arm"], c["seed"]), {}), "arm": c["arm"], "seed": c["seed"], "status": "used",
                 "eval_csv": c["csv"]} for c in coverage if c["arm"] in (cfg.ours, cfg.base)]
    others = [e for e in listed if e["status"] != "used"]
    unknown = sorted(set(notes) - {(c["arm"], c["seed"]) for c in compared})
    if unknown:
        raise ValueError(f"{runs_file}: lists {unknown} as used, but runs compares no such (arm, seed)")
    reports = write_success_and_angle_reports(
        {name: results[name] for name in (cfg.ours, cfg.base)},
        out,
        cfg.title,
        [(cfg.ours, cfg.base)],
        cfg.budget,
        cfg.threshold,
        cfg.angle_threshold,
        prior_steps=cfg.prior_transitions or None,
        runs=compared + others,
        baselines=cfg.baselines,
    )
    short = [c for c in coverage if c["short_of_budget"]]
    (out / "coverage.json").write_text(json.dumps({"budget": cfg.budget, "runs": coverage}, indent=1))
    for folder in (out, out.with_name(out.name + "_angle")):
        report = json.loads((folder / "results.json").read_text())
        (folder / "results.json").write_text(json.dumps({**report, "coverage": coverage}, indent=2))
    if short:
        note = [
            "",
            f"Runs that end before the {cfg.budget}-step budget (a '-' for them means not by their last "
            "evaluation):",
            *[f"- {c['arm']} seed {c['seed']}: last evaluation at {c['last_env_steps']}" for c in short],
        ]
        for folder in (out, out.with_name(out.name + "_angle")):
            md = folder / "results.md"
            md.write_text(md.read_text() + "\n".join(note) + "\n")
        print("\n".join(note), flush=True)
    if runs_file is not None:
        print(f"runs listed from {runs_file}", flush=True)
    for metric, report in reports.items():
        for key, compared in report["comparisons"].items():
            for crossing, both in compared.items():
                for which, v in both.items():
                    if v is not None:
                        print(f"{metric} {key} {crossing} {which}: {v['value']} {v.get('ci95')} "
                              f"p={v.get('p')} {v['why']}", flush=True)


if __name__ == "__main__":
    main()
