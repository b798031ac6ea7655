"""Training metrics: a CSV people can load, TensorBoard (and optional W&B) for live curves, PNG plots to look
at.

Evaluations are few and precious (the paper evaluates every 12k steps), so each one is written to the CSV at
once, by rewriting the whole (small) file atomically: a kill never leaves half a line. The plots are re-drawn
from the CSV, which makes them survive a resume unchanged.
"""

from __future__ import annotations

import csv
import io
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

from reboot_lerobot.data.atomic import atomic_write_text

logger = logging.getLogger(__name__)


def _tensorboard_writer(log_dir: Path):
    """TensorBoard is an optional extra: without it the run goes on with eval.csv and W&B, and says so
    once."""
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        logger.warning(
            "TensorBoard logs are off: the tensorboard package is not installed "
            "(pip install 'reboot-lerobot[tensorboard]', or pass --tensorboard=false to silence this)")
        return None
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir=str(log_dir))


class MetricsLog:
    """Append-only evaluation log (CSV) plus scalar training logs (TensorBoard, optional W&B)."""

    def __init__(self, out_dir: Path, tensorboard: bool = True, wandb_project: str | None = None,
                 run_name: str | None = None):
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.eval_csv = self.out_dir / "eval.csv"
        self._tb = None
        if tensorboard:
            self._tb = _tensorboard_writer(self.out_dir / "tensorboard")
        self._wandb = None
        if wandb_project:
            import wandb

            self._wandb = wandb.init(
                project=wandb_project, name=run_name, dir=str(self.out_dir), resume="allow"
            )

    def log_train(self, step: int, values: Mapping[str, float]) -> None:
        if self._tb is not None:
            for k, v in values.items():
                self._tb.add_scalar(f"train/{k}", float(v), step)
        if self._wandb is not None:
            self._wandb.log({f"train/{k}": float(v) for k, v in values.items()}, step=step)

    def log_eval(self, row: Mapping[str, float]) -> None:
        """Append one evaluation (atomically: temp file, fsync, rename); `row` must hold `env_steps` and
        `wall_s`."""
        rows = read_eval_csv(self.eval_csv) if self.eval_csv.exists() else []
        write_eval_csv(self.eval_csv, [*rows, dict(row)])
        if self._tb is not None:
            for k, v in row.items():
                if k != "env_steps":
                    self._tb.add_scalar(f"eval/{k}", float(v), int(row["env_steps"]))
            self._tb.flush()
        if self._wandb is not None:
            self._wandb.log({f"eval/{k}": float(v) for k, v in row.items()}, step=int(row["env_steps"]))

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
        if self._wandb is not None:
            self._wandb.finish()


def read_eval_csv(path: Path) -> list[dict[str, float]]:
    """The evaluation rows; a last line cut short (a file an older version appended to) is skipped."""
    with Path(path).open() as f:
        rows = list(csv.DictReader(f))
    out = []
    for i, row in enumerate(rows):
        try:
            out.append({k: float(v) for k, v in row.items()})
        except (TypeError, ValueError):
            if i != len(rows) - 1:
                raise ValueError(f"{path}: row {i + 2} is damaged ({row}); fix or remove it") from None
            logger.warning("%s: skipped a last line cut short (%s)", path, row)
    return out


def _plain(v: object) -> object:
    return int(v) if isinstance(v, float) and v.is_integer() else v


def write_eval_csv(path: Path, rows: Sequence[Mapping[str, float]]) -> None:
    """Replace the CSV with `rows` in one atomic step (the header from the first row)."""
    buf = io.StringIO()
    if rows:
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        for r in rows:
            writer.writerow({k: _plain(r[k]) for k in rows[0]})
    atomic_write_text(path, buf.getvalue())


def truncate_eval_csv(path: Path, max_env_steps: int) -> None:
    """Drop evaluations newer than a checkpoint, so a resumed run does not log them twice."""
    path = Path(path)
    if not path.exists():
        return
    rows = read_eval_csv(path)
    keep = [r for r in rows if r["env_steps"] <= max_env_steps]
    if len(keep) != len(rows) or not path.read_text().endswith("\n"):  # also drops a line cut short
        write_eval_csv(path, keep)


def plot_curves(
    runs: Mapping[str, Sequence[Mapping[str, float]]],
    out_png: Path,
    metric: str = "success_rate",
    threshold: float | None = None,
    title: str = "",
    baselines: Mapping[str, float] | None = None,
) -> None:
    """Success vs environment steps and vs wall-clock, one line per run (several seeds: mean and min/max
    band).

    Where some seeds' runs end sooner than others', the mean and band go on over the longer runs, dashed
    (the legend gives how many seeds the solid part averages). `baselines` (e.g. {"hold": 0.06, "random":
    0.2}, measured on the same starts and horizon) are drawn as dotted lines: a curve is read against what a
    trivial policy already scores."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for label, rows in runs.items():
        seeds = _split_seeds(rows)
        for ax, xkey in zip(axes, ("env_steps", "wall_s"), strict=True):
            xs = [np.array([r[xkey] for r in s]) for s in seeds]
            ys = [np.array([r[metric] for r in s]) for s in seeds]
            n, longest = min(len(y) for y in ys), max(len(y) for y in ys)
            if longest == 0:
                continue
            # per evaluation index: x, mean, min, max over the seeds that have it
            cols = [[i for i, y in enumerate(ys) if len(y) > k] for k in range(longest)]
            x = np.array([np.mean([xs[i][k] for i in c]) for k, c in enumerate(cols)])
            y = [np.array([ys[i][k] for i in c]) for k, c in enumerate(cols)]
            mean, lo, hi = (np.array([f(v) for v in y]) for f in (np.mean, np.min, np.max))
            (line,) = ax.plot(x[: max(n, 1)], mean[: max(n, 1)], label=f"{label} (n={len(seeds)})")
            if longest > n:
                ax.plot(x[max(n - 1, 0):], mean[max(n - 1, 0):], ls="--", color=line.get_color(),
                        label=f"{label}, the longer runs only")
            if len(seeds) > 1:
                ax.fill_between(x, lo, hi, alpha=0.2, color=line.get_color())
    for ax, xlabel in zip(axes, ("environment steps", "wall-clock (s)"), strict=True):
        if threshold is not None:
            ax.axhline(threshold, ls="--", c="grey", lw=1)
        for k, (name, value) in enumerate((baselines or {}).items()):
            ax.axhline(
                value, ls=":", lw=1.2, c=("black", "tab:brown", "tab:pink")[k % 3], label=f"{name} baseline"
            )
        ax.set_xlabel(xlabel)
        ax.set_ylabel(metric.replace("_", " "))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    Path(out_png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)


def _split_seeds(rows: Sequence[Mapping[str, float]]) -> list[list[Mapping[str, float]]]:
    """Rows carrying a `seed` column are grouped per seed; otherwise they are one run."""
    if rows and "seed" in rows[0]:
        by_seed: dict[float, list[Mapping[str, float]]] = {}
        for r in rows:
            by_seed.setdefault(r["seed"], []).append(r)
        return list(by_seed.values())
    return [list(rows)]


# Evaluation metrics where smaller is better: a threshold on them is reached from above.
LOWER_IS_BETTER = frozenset({"final_angle_deg", "drop_rate"})


def reaches(value: float, threshold: float, metric: str) -> bool:
    """Whether one evaluation's `metric` is at or past `threshold` (NaN never is)."""
    return value <= threshold if metric in LOWER_IS_BETTER else value >= threshold


def steps_to_threshold(rows: Sequence[Mapping[str, float]], threshold: float, metric: str = "success_rate",
                       key: str = "env_steps") -> float | None:
    """First evaluation at which `metric` reaches `threshold` (None if never)."""
    for r in rows:
        if reaches(r[metric], threshold, metric):
            return r[key]
    return None
