"""`reboot-train-vice`: a VICE goal classifier from a goal-image dataset and negative (replay) datasets.

    reboot-train-vice --goal.root=outputs/goals/three_prong_pose_a \
        --negatives='[{root: outputs/train/pose_a/replay}]' --output_dir=outputs/vice/pose_a --steps=500

Writes `<output_dir>/pretrained_model` (a LeRobot checkpoint: config.json + model.safetensors, loadable with
`ViceRewardModel.from_pretrained` / `load_vice`), `eval.json` (accuracy and ROC-AUC on held-out goal and
non-goal episodes) and `scores.png` (held-out score histograms). Datasets are local roots or repo ids.
"""

import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import draccus
import numpy as np

import reboot_lerobot  # noqa: F401  (headless GL defaults before anything imports mujoco)
from reboot_lerobot.checks import check_fields
from reboot_lerobot.cli.entry import run_cli
from reboot_lerobot.data.schemas import IMAGE_PREFIX, image_key
from reboot_lerobot.rewards.frames import DatasetRef

logger = logging.getLogger(__name__)


@dataclass
class TrainViceConfig:
    goal: DatasetRef = field(default_factory=DatasetRef)  # positives: the task's goal images
    negatives: list[DatasetRef] = field(default_factory=list)  # replay observations (any number of datasets)
    output_dir: str = "outputs/vice"
    cameras: list[str] | None = None  # default: every camera of the goal dataset
    steps: int = 500
    goals_per_batch: int = 256  # paper: 512 = 256 goals + 256 replay samples
    replay_per_batch: int = 256
    holdout_fraction: float = 0.2  # of each dataset's episodes, never trained on
    exclude_successes: bool = True  # drop negative frames next to a `next.success` flag
    max_negative_frames: int | None = 20000  # per negative dataset, subsampled before decoding
    lr: float = 3e-4
    pretrained_weights: str | None = None  # torchvision MobileNetV3-Small state dict: path or hf://repo/file
    width_mult: float = 1.0
    shared_encoder: bool = False
    freeze_encoder: bool = False
    # eq. (2)'s regularisers (ViceConfig; the paper's values): targets 1 - s/2 and s/2, mixup Beta(a, a) in
    # embedding space (0: off), gradient-penalty weight, DrQ shift in pixels (0: off)
    label_smoothing: float = 0.2
    mixup_alpha: float = 1.0
    gradient_penalty_weight: float = 10.0
    augmentation_pad: int = 4
    device: str = "cpu"
    seed: int = 0
    num_threads: int | None = None  # torch CPU threads (None: torch's default)
    log_every: int = 25
    push_to_hub: bool = False
    repo_id: str | None = None

    def __post_init__(self) -> None:
        # Every number at parse time, before any dataset is read.
        check_fields(
            self,
            steps=">=1",
            goals_per_batch=">=1",
            replay_per_batch=">=1",
            holdout_fraction="(0,1)",
            max_negative_frames=">=1?",
            lr=">0",
            width_mult=">0",
            seed=">=0",
            num_threads=">=1?",
            log_every=">=1",
            label_smoothing="[0,1)",
            mixup_alpha=">=0",
            gradient_penalty_weight=">=0",
            augmentation_pad=">=0",
        )

    def validate(self) -> None:
        if not (self.goal.root or self.goal.repo_id):
            raise ValueError("--goal.root or --goal.repo_id is required (the goal-image dataset)")
        if not self.negatives:
            raise ValueError("--negatives is empty: pass at least one replay dataset, e.g. '[{root: path}]'")
        for i, neg in enumerate(self.negatives):
            if not (neg.root or neg.repo_id):
                raise ValueError(f"--negatives[{i}] needs root or repo_id")
        if self.steps < 1 or self.goals_per_batch < 1 or self.replay_per_batch < 1:
            raise ValueError("--steps, --goals_per_batch and --replay_per_batch must be >= 1")
        if self.push_to_hub and not self.repo_id:
            raise ValueError("--push_to_hub=true needs --repo_id=<user>/<name>")
        if self.push_to_hub:
            from lerobot_policy_vice.modeling_vice import hub_offline

            if hub_offline():
                raise RuntimeError(
                    "--push_to_hub=true but HF_HUB_OFFLINE is set; train offline without pushing"
                )


def _goal_cameras(cfg: TrainViceConfig) -> list[str]:
    if cfg.cameras:
        return list(cfg.cameras)
    from lerobot.datasets.io_utils import load_info

    from reboot_lerobot.data.reader import DatasetSource, resolve_root

    info = load_info(resolve_root(DatasetSource(repo_id=cfg.goal.repo_id, root=cfg.goal.root))).to_dict()
    cams = [
        k.removeprefix(IMAGE_PREFIX) for k in info["features"] if k.startswith(IMAGE_PREFIX)
    ]
    if not cams:
        raise ValueError(f"goal dataset {cfg.goal.name!r} has no observation.images.* feature")
    return cams


def train_vice(cfg: TrainViceConfig) -> dict:
    """Run the whole command; returns the evaluation record (also written to eval.json)."""
    import torch
    from lerobot_policy_vice import ViceConfig, ViceRewardModel

    from reboot_lerobot.progress import progress_bar
    from reboot_lerobot.rewards import ViceTrainer
    from reboot_lerobot.rewards.frames import concat_splits, image_shape, load_split
    from reboot_lerobot.rewards.plots import plot_score_histograms

    cfg.validate()
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    cameras = _goal_cameras(cfg)
    keys = [image_key(c) for c in cameras]
    h, w = image_shape(cfg.goal, keys[0])
    if h != w:
        raise ValueError(
            f"goal images are {h}x{w}; VICE expects square images (the sim and the hand record them)"
        )
    for ref in cfg.negatives:
        for key in keys:
            if image_shape(ref, key) != (h, w):
                raise ValueError(
                    f"{ref.name!r} {key} is {image_shape(ref, key)}, the goal images are {(h, w)}"
                )

    t0 = time.perf_counter()
    goal = load_split(cfg.goal, keys, cfg.holdout_fraction, rng)
    neg = concat_splits(
        [
            load_split(ref, keys, cfg.holdout_fraction, rng, cfg.max_negative_frames, cfg.exclude_successes)
            for ref in cfg.negatives
        ]
    )
    logger.info(
        "VICE data: %d/%d goal frames (train/held-out), %d/%d negative frames, loaded in %.1f s",
        len(goal),
        len(next(iter(goal.heldout.values()))),
        len(neg),
        len(next(iter(neg.heldout.values()))),
        time.perf_counter() - t0,
    )

    vcfg = ViceConfig(
        cameras=cameras,
        image_size=h,
        width_mult=cfg.width_mult,
        shared_encoder=cfg.shared_encoder,
        freeze_encoder=cfg.freeze_encoder,
        label_smoothing=cfg.label_smoothing,
        mixup_alpha=cfg.mixup_alpha,
        gradient_penalty_weight=cfg.gradient_penalty_weight,
        augmentation_pad=cfg.augmentation_pad,
        pretrained_weights=cfg.pretrained_weights,
        learning_rate=cfg.lr,
        device=cfg.device,
        push_to_hub=cfg.push_to_hub,
        repo_id=cfg.repo_id,
    )
    trainer = ViceTrainer(ViceRewardModel(vcfg), lr=cfg.lr, device=cfg.device, seed=cfg.seed)
    n_goal, n_neg = len(goal), len(neg)
    info: dict = {}
    t0 = time.perf_counter()
    with progress_bar(range(cfg.steps), desc="VICE", unit="step") as bar:
        for step in bar:
            gi = rng.integers(0, n_goal, cfg.goals_per_batch)
            ni = rng.integers(0, n_neg, cfg.replay_per_batch)
            info = trainer.update({k: goal.train[k][gi] for k in keys}, {k: neg.train[k][ni] for k in keys})
            if step % max(1, cfg.log_every) == 0 or step == cfg.steps - 1:
                bar.set_postfix(
                    loss=f"{info['loss']:.3f}", bce=f"{info['bce']:.3f}", gp=f"{info['gradient_penalty']:.3f}"
                )
    train_s = time.perf_counter() - t0

    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = trainer.save(out / "pretrained_model")
    goal_logits, neg_logits = trainer.logits(goal.heldout), trainer.logits(neg.heldout)
    from reboot_lerobot.rewards.metrics import separation_metrics

    heldout = separation_metrics(goal_logits, neg_logits)
    record = {
        "heldout": heldout,
        "train_subset": trainer.evaluate(
            {k: v[: len(goal_logits)] for k, v in goal.train.items()},
            {k: v[: len(neg_logits)] for k, v in neg.train.items()},
        ),
        "steps": cfg.steps,
        "train_seconds": round(train_s, 2),
        "updates_per_s": round(cfg.steps / train_s, 3),
        "last_update": info,
        "heldout_goal_episodes": goal.heldout_episodes,
        "heldout_negative_episodes": neg.heldout_episodes,
        "checkpoint": str(ckpt),
        "config": asdict(cfg),
    }
    (out / "eval.json").write_text(json.dumps(record, indent=2, default=str))
    plot_score_histograms(
        goal_logits,
        neg_logits,
        out / "scores.png",
        f"held-out: accuracy {heldout['accuracy']:.3f}, ROC-AUC {heldout['roc_auc']:.3f} ({cfg.steps} steps)",
    )
    if cfg.push_to_hub:
        trainer.push_to_hub(cfg.repo_id)
    logger.info(
        "VICE held-out: accuracy %.3f, ROC-AUC %.3f -> %s", heldout["accuracy"], heldout["roc_auc"], ckpt
    )
    return record


@draccus.wrap()
def _main(cfg: TrainViceConfig) -> None:
    from reboot_lerobot.data.writer_lock import acquire

    with acquire(cfg.output_dir, flag="--output_dir"):  # one writer per output folder
        record = train_vice(cfg)
    print(json.dumps({"checkpoint": record["checkpoint"], **record["heldout"]}))


def main() -> None:
    logging.basicConfig(level=logging.INFO)
    run_cli(_main)


if __name__ == "__main__":
    main()
