"""Dataset cards: our per-kind Jinja template fills LeRobot's own card (``create_lerobot_dataset_card``).

The kind-specific text (object, goal pose, collection procedure, reward provenance, feature table) is rendered
from ``datasets_cards/<kind>.md.j2`` and becomes the ``dataset_description`` of LeRobot's template, which adds
the Hub metadata header, the ``info.json`` dump and the citation block.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jinja2

from reboot_lerobot.data.meta import read_reboot_meta
from reboot_lerobot.data.schemas import KINDS, RewardSource, camera_names

# Shipped inside the package (wheel package data); the repo-root `datasets_cards/` is a link to this folder.
CARDS_DIR = Path(__file__).resolve().parents[1] / "datasets_cards"
LICENSE = "apache-2.0"
PAPER = "REBOOT: Reuse Data for Bootstrapping Efficient Real-World Dexterous Manipulation (CoRL 2023)"
CITATION = """@inproceedings{hu2023reboot,
  title     = {REBOOT: Reuse Data for Bootstrapping Efficient Real-World Dexterous Manipulation},
  author    = {Hu, Zheyuan and Rovinsky, Aaron and Luo, Jianlan and Kumar, Vikash and Gupta, Abhishek
               and Levine, Sergey},
  booktitle = {Conference on Robot Learning (CoRL)},
  year      = {2023}
}"""


def _names_summary(names: Any) -> str:
    if not names:
        return ""
    names = list(names)
    return ", ".join(map(str, names)) if len(names) <= 4 else f"{names[0]} … {names[-1]} ({len(names)})"


def _environment() -> jinja2.Environment:
    if not CARDS_DIR.is_dir():
        raise FileNotFoundError(f"card templates not found at {CARDS_DIR}; reinstall reboot-lerobot "
                                "(its wheel ships them as package data, reboot_lerobot/datasets_cards/*.j2)")
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(CARDS_DIR)),
        undefined=jinja2.ChainableUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )
    env.filters["names_summary"] = _names_summary
    return env


def render_description(root: str | Path) -> str:
    """The kind-specific markdown of the dataset at ``root`` (from info.json + meta/reboot.json)."""
    from lerobot.datasets import LeRobotDatasetMetadata

    root = Path(root)
    meta = read_reboot_meta(root)
    kind = meta.get("kind")
    if kind not in KINDS:
        raise ValueError(
            f"{root}/meta/reboot.json has kind={kind!r}; a REBOOT dataset card needs one of {KINDS} "
            "(write the dataset with reboot_lerobot.data.EpisodeWriter(reboot_meta={'kind': ...}))"
        )
    ds_meta = LeRobotDatasetMetadata(meta.get("repo_id", "local/" + root.name), root=root)
    info = ds_meta.info
    features = {k: v for k, v in info.features.items()
                if k not in ("timestamp", "frame_index", "episode_index", "index", "task_index")}
    storage = sorted({ft["dtype"] for ft in features.values() if ft["dtype"] in ("image", "video")})
    ctx = {**meta, "features": features, "fps": info.fps, "robot_type": info.robot_type,
           "total_episodes": info.total_episodes, "total_frames": info.total_frames,
           "tasks": list(ds_meta.tasks.index) if ds_meta.tasks is not None else [],
           "cameras": camera_names(features), "storage": " + ".join(storage) or "none",
           "reward_sources": ", ".join(f"{int(s)} = {s.name}" for s in RewardSource)}
    return _environment().get_template(f"{kind}.md.j2").render(**ctx)


def build_card(root: str | Path, repo_id: str | None = None, tags: list[str] | None = None,
               license: str = LICENSE):
    """A ``huggingface_hub.DatasetCard`` made by LeRobot's card machinery with our description (so its front
    matter has the keys LeRobot's own ``push_to_hub`` writes; tests/hub checks that)."""
    from lerobot.datasets import LeRobotDatasetMetadata
    from lerobot.datasets.utils import create_lerobot_dataset_card

    root = Path(root)
    meta = read_reboot_meta(root)
    repo_id = repo_id or meta.get("repo_id") or f"local/{root.name}"
    info = LeRobotDatasetMetadata(repo_id, root=root).info
    card_tags = ["reboot", "dexterous-manipulation", meta.get("kind", "dataset")]
    card_tags += [t for t in (meta.get("object"), meta.get("task")) if t] + list(tags or [])
    return create_lerobot_dataset_card(tags=card_tags, dataset_info=info, license=license, repo_id=repo_id,
                                       dataset_description=render_description(root), paper=PAPER,
                                       citation_bibtex=CITATION)


def write_card(root: str | Path, repo_id: str | None = None, tags: list[str] | None = None) -> Path:
    """Render the card into ``<root>/README.md`` (LeRobot's loaders ignore it; the Hub shows it)."""
    path = Path(root) / "README.md"
    build_card(root, repo_id, tags).save(str(path))
    return path
