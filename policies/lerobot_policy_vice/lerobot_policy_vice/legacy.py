"""Checkpoints saved while VICE was a LeRobot *policy* (`PreTrainedConfig`, before it became a reward model).

Their weights are unchanged; their `config.json` also holds the policy-only fields (`n_obs_steps`,
`normalization_mapping`, `use_amp`, ...), which `RewardModelConfig` does not know. `load_config` drops them
when it reads a checkpoint, so `ViceRewardModel.from_pretrained` loads old and new folders alike. For stock
LeRobot (`RewardModelConfig.from_pretrained`, `make_reward_model`, `lerobot-train --reward_model.path=...`),
convert a folder once:

    python -m lerobot_policy_vice.legacy <checkpoint_dir> [--out <new_dir>]   # in place without --out
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

import draccus
from huggingface_hub import hf_hub_download
from huggingface_hub.constants import CONFIG_NAME

from .configuration_vice import ViceConfig


def policy_only_keys(raw: dict[str, Any]) -> list[str]:
    """The keys of a saved config that `ViceConfig` (a reward-model config) has no field for."""
    known = {f.name for f in dataclasses.fields(ViceConfig)} | {"type"}
    return sorted(k for k in raw if k not in known)


def _config_file(path: str | Path, **hub_kwargs: Any) -> Path:
    local = Path(path)
    if local.is_dir():
        return local / CONFIG_NAME
    return Path(hf_hub_download(repo_id=str(path), filename=CONFIG_NAME, **hub_kwargs))


def load_config(path: str | Path, **hub_kwargs: Any) -> ViceConfig:
    """The `ViceConfig` of a checkpoint folder or Hub repo, whether saved as a policy or as a reward model."""
    raw = json.loads(_config_file(path, **hub_kwargs).read_text())
    if raw.get("type", "vice") != "vice":
        raise ValueError(f"{path} holds a '{raw['type']}' checkpoint, not a 'vice' one.")
    clean = {k: v for k, v in raw.items() if k not in policy_only_keys(raw) and k != "type"}
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(clean, f)
    try:
        with draccus.config_type("json"):
            return draccus.parse(ViceConfig, f.name, args=[])
    finally:
        Path(f.name).unlink(missing_ok=True)


def convert_checkpoint(src: str | Path, out: str | Path | None = None) -> Path:
    """Rewrite a policy-era checkpoint's `config.json` as a reward-model config (in place, or into `out`)."""
    src = Path(src)
    dst = Path(out) if out is not None else src
    if dst != src:
        shutil.copytree(src, dst, dirs_exist_ok=True)
    load_config(src)._save_pretrained(dst)
    return dst


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        description="Convert a policy-era VICE checkpoint to a LeRobot reward model."
    )
    ap.add_argument("checkpoint", help="folder with config.json + model.safetensors")
    ap.add_argument("--out", default=None, help="write the converted checkpoint here (default: in place)")
    args = ap.parse_args(argv)
    print(convert_checkpoint(args.checkpoint, args.out))


if __name__ == "__main__":
    main()
