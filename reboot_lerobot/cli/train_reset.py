"""`reboot-train-reset`: train the paper's two reset policies with stock `lerobot-train`.

    reboot-train-reset --dataset.root=outputs/reset_demos --object=football \
        --output_dir=outputs/reset_policies
    reboot-train-reset --dataset.repo_id=<user>/reboot_reset_demos [--dataset.revision=v3.0] --object=football

writes `<output_dir>/multi_object` (all objects' demos) and `<output_dir>/single_object_<object>` (this
object's demos only), each a normal lerobot-train output (checkpoints/last/pretrained_model), plus
`train_reset.json` with the wall time of each run. `--policy.type=act` trains LeRobot's ACT instead of the
small `resetbc`.
"""

from __future__ import annotations

import json
import logging
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path

import draccus

from reboot_lerobot.checks import check_fields
from reboot_lerobot.cli.entry import run_cli
from reboot_lerobot.errors import BadValueError
from reboot_lerobot.reset.train import (
    MULTI_DIR,
    PolicyArgs,
    episodes_of,
    lerobot_train_command,
    objects_in,
    run_lerobot_train,
    single_dir,
)

DEFAULT_ROOT = Path("outputs/reset_demos")


@dataclass
class ResetDemosConfig:
    # Local dataset folder. Unset: the Hub dataset --dataset.repo_id if it names one, else
    # outputs/reset_demos.
    root: Path | None = None
    repo_id: str = "local/reboot_reset_demos"  # <user>/<name>: a Hub dataset (downloaded to the Hub cache)
    # Hub branch, tag or commit; None: LeRobot's v3.0 (as stock LeRobot resolves it)
    revision: str | None = None

    def local_root(self) -> Path:
        """The folder to train from: ``root``, or the Hub dataset's cached snapshot (downloaded if needed)."""
        if self.root is not None:
            return Path(self.root)
        if self.repo_id.startswith("local/"):
            return DEFAULT_ROOT
        from reboot_lerobot.data.hub_fetch import download_dataset

        return download_dataset(self.repo_id, self.revision)


@dataclass
class TrainResetConfig:
    dataset: ResetDemosConfig = field(default_factory=ResetDemosConfig)
    # The current experiment's object (single-object policy); None = the only object, if there is one.
    object: str | None = None
    which: str = "both"  # "both", "multi" or "single"
    output_dir: Path = Path("outputs/reset_policies")
    overwrite: bool = False
    policy: PolicyArgs = field(default_factory=lambda: PolicyArgs(type="resetbc"))
    steps: int = 3000
    batch_size: int = 64
    device: str = "cpu"
    num_workers: int = 1  # one loader process overlaps PNG decoding with the update (docs/reset.md)
    torch_threads: int | None = None  # OMP_NUM_THREADS for lerobot-train (1 is best on a busy 2-core box)
    seed: int = 1000

    def __post_init__(self) -> None:
        if self.which not in ("both", "multi", "single"):
            raise ValueError(f"which={self.which!r}: use 'both', 'multi' or 'single'")
        check_fields(self, steps=">=1", batch_size=">=1", num_workers=">=0", torch_threads=">=1?", seed=">=0")


def run(cfg: TrainResetConfig) -> dict:
    root, repo = cfg.dataset.local_root(), cfg.dataset.repo_id
    if not (root / "meta" / "info.json").is_file():
        raise BadValueError(
            f"--dataset.root={root}: no reset-demo dataset there (no meta/info.json); record one "
            "with reboot-record, e.g. reboot-record --dataset.root=outputs/reset_demos"
        )
    objs = objects_in(root, repo)
    obj = cfg.object or (objs[0] if len(objs) == 1 else None)
    if cfg.which != "multi" and obj is None:
        raise ValueError(f"--object is needed for the single-object policy (objects in the demos: {objs})")
    jobs: list[tuple[str, list[int] | None]] = []
    if cfg.which in ("both", "multi"):
        jobs.append((MULTI_DIR, None))
    if cfg.which in ("both", "single"):
        jobs.append((single_dir(obj), episodes_of(root, repo, obj)))
    cfg.output_dir.mkdir(parents=True, exist_ok=True)
    summary: dict = {
        "dataset": str(root),
        "repo_id": repo,
        "revision": cfg.dataset.revision,
        "objects": objs,
        "object": obj,
        "policy": asdict(cfg.policy),
        "steps": cfg.steps,
        "batch_size": cfg.batch_size,
        "runs": {},
    }
    for name, episodes in jobs:
        out = cfg.output_dir / name
        if out.exists():
            if not cfg.overwrite:
                raise FileExistsError(
                    f"{out} exists; pass --overwrite=true to retrain it, or another --output_dir"
                )
            shutil.rmtree(out)
        cmd = lerobot_train_command(root, repo, out, cfg.policy, cfg.steps, cfg.batch_size, episodes=episodes,
                                    device=cfg.device, num_workers=cfg.num_workers, seed=cfg.seed)
        res = run_lerobot_train(
            cmd,
            cfg.steps,
            desc=f"lerobot-train {name}",
            log_path=cfg.output_dir / f"{name}.log",
            torch_threads=cfg.torch_threads,
        )
        summary["runs"][name] = {
            "output_dir": str(out),
            "episodes": episodes,
            "seconds": round(res.seconds, 1),
            "steps_per_s": round(cfg.steps / res.seconds, 2),
            "first_loss": res.losses[0] if res.losses else None,
            "last_loss": res.losses[-1] if res.losses else None,
        }
        print(f"{name}: {cfg.steps} steps in {res.seconds:.0f} s -> {out}")
    (cfg.output_dir / "train_reset.json").write_text(json.dumps(summary, indent=2))
    return summary


def main() -> None:
    from reboot_lerobot.data.writer_lock import acquire

    def body() -> dict:
        cfg = draccus.parse(TrainResetConfig)
        with acquire(cfg.output_dir, flag="--output_dir"):  # one writer per output folder
            return run(cfg)

    logging.basicConfig(level=logging.INFO)
    run_cli(body)


if __name__ == "__main__":
    main()
