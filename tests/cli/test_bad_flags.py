"""Every bad number on a command line is refused at parse time as one line naming the field, the value and the
allowed range, before a robot connects or a dataset is created; never draccus's "Couldn't instantiate
class"."""

from __future__ import annotations

import dataclasses
import math
import sys
import types
import typing
from pathlib import Path

import pytest
from lerobot_policy_rlpd import RLPDConfig

from reboot_lerobot.cli.calibrate_drop import CalibrateDropConfig
from reboot_lerobot.cli.collect_goals import CollectGoalsConfig
from reboot_lerobot.cli.eval_reset import EvalResetConfig
from reboot_lerobot.cli.freeze_rewards import FreezeConfig
from reboot_lerobot.cli.record import RecordResetConfig
from reboot_lerobot.cli.sim_rollout import SimRolloutConfig
from reboot_lerobot.cli.train_reset import TrainResetConfig
from reboot_lerobot.cli.train_vice import TrainViceConfig
from reboot_lerobot.data.goals import GoalProcedure
from reboot_lerobot.learner.gym_train import GymTrainConfig
from reboot_lerobot.learner.prior_config import PriorSourceConfig
from reboot_lerobot.loop.config import (
    LearnerConfig,
    RebootTrainConfig,
    ResetConfig,
    RewardConfig,
    TransportConfig,
)
from reboot_lerobot.teleop.config_spacemouse import SpaceMouseConfig

NAN, INF = float("nan"), float("inf")

# Every config a command line fills, as it is built with its required fields.
CONFIGS = {
    "reboot-record": lambda **kw: RecordResetConfig(**kw),
    "reboot-collect-goals": lambda **kw: CollectGoalsConfig(**kw),
    "goal procedure": lambda **kw: GoalProcedure(**kw),
    "reboot-freeze-rewards": lambda **kw: FreezeConfig(**{"root": "r", "checkpoint": "c", **kw}),
    "reboot-train-vice": lambda **kw: TrainViceConfig(**kw),
    "reboot-train-reset": lambda **kw: TrainResetConfig(**kw),
    "reboot-eval-reset": lambda **kw: EvalResetConfig(**kw),
    "reboot-sim-rollout": lambda **kw: SimRolloutConfig(**kw),
    "reboot-calibrate-drop": lambda **kw: CalibrateDropConfig(**{"output": "/nonexistent/ref.npz", **kw}),
    "reboot-train": lambda **kw: RebootTrainConfig(**{"reward": RewardConfig(type="ground_truth"), **kw}),
    "reboot-train --reset.*": lambda **kw: ResetConfig(**{"mode": "oracle", **kw}),
    "reboot-train --reward.*": lambda **kw: RewardConfig(**{"type": "ground_truth", **kw}),
    "reboot-train --learner.*": lambda **kw: LearnerConfig(**kw),
    "reboot-train --transport.*": lambda **kw: TransportConfig(**kw),
    "--prior[i].*": lambda **kw: PriorSourceConfig(**{"root": "r", **kw}),
    "reboot-rl-gym": lambda **kw: GymTrainConfig(**kw),
    "--teleop.*": lambda **kw: SpaceMouseConfig(**kw),
    "--policy.*": lambda **kw: RLPDConfig(**kw),
}
# Integers that may be negative (none so far).
NEGATIVE_OK: set[str] = set()


def _numeric_fields(cls) -> list[tuple[str, type]]:
    """Scalar int / float fields (optional or not); lists are checked by their own configs."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if typing.get_origin(hint) not in (None, typing.Union, types.UnionType):
            continue
        args = typing.get_args(hint) or (hint,)
        kinds = [a for a in args if a in (int, float)]
        if kinds and bool not in args:
            out.append((f.name, float if float in kinds else int))
    return out


CASES = [(cmd, name, value) for cmd, make in CONFIGS.items()
         for name, kind in _numeric_fields(type(make()))
         for value in ((NAN, INF, -INF) if kind is float else (() if name in NEGATIVE_OK else (-1,)))]


@pytest.mark.parametrize(("cmd", "name", "value"), CASES, ids=[f"{c}:{n}={v}" for c, n, v in CASES])
def test_every_bad_number_is_refused_naming_the_field_and_value(cmd: str, name: str, value: float) -> None:
    with pytest.raises(ValueError) as info:
        CONFIGS[cmd](**{name: value})
    msg = str(info.value)
    assert name in msg, msg
    if isinstance(value, float) and math.isnan(value):
        assert "nan" in msg, msg


@pytest.mark.parametrize(("module", "argv", "field"), [
    ("record", ["--expert_noise_xy=nan"], "expert_noise_xy=nan"),
    ("record", ["--num_episodes=-3"], "num_episodes=-3"),
    ("record", ["--robot.type=reboot_hand_sim", "--robot.seed=-1"], "robot.seed=-1"),
    ("collect_goals", ["--random_scale=nan"], "random_scale=nan"),
    ("collect_goals", ["--close_s=inf"], "close_s=inf"),
    ("train", ["--reward.type=ground_truth", "--start_steps=-1"], "start_steps=-1"),
    ("train", ["--reward.type=ground_truth", "--learner.prior_fraction=nan"], "learner.prior_fraction=nan"),
    ("train_vice", ["--lr=nan"], "lr=nan"),
    ("train_vice", ["--label_smoothing=1.0"], "label_smoothing=1.0"),
    ("train_vice", ["--augmentation_pad=-1"], "augmentation_pad=-1"),
    ("freeze_rewards", ["--root=r", "--checkpoint=c", "--batch_size=0"], "batch_size=0"),
])
def test_a_bad_flag_is_one_line_before_anything_moves(tmp_path: Path, monkeypatch, capsys, module: str,
                                                      argv: list[str], field: str) -> None:
    import importlib

    cli = importlib.import_module(f"reboot_lerobot.cli.{module}")
    root = tmp_path / "dataset"
    where = {"record": [f"--dataset.root={root}"], "collect_goals": [f"--root={root}"],
             "train": [f"--output_dir={root}"], "train_vice": [f"--output_dir={root}"]}.get(module, [])
    monkeypatch.setattr(sys, "argv", [f"reboot-{module}", *where, *argv])
    with pytest.raises(SystemExit) as exit_info:
        cli.main()
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_info.value.code == 2 and len(err) == 1, err
    assert field in err[0] and "must be" in err[0] and "Couldn't instantiate" not in err[0]
    assert not root.exists()  # no dataset (or run folder) was created
