"""The `reboot-*` console scripts: a table of commands and a launcher that answers `--help` without torch.

Most command configs derive from LeRobot's choice registries (`RobotConfig`, `TeleoperatorConfig`, the
policy's `PreTrainedConfig`); importing any of them imports torch (`lerobot.robots` ->
`lerobot.lerobot_types`), 5-15 s on a cold CPU box. So `--help` prints the text draccus renders for the
command, kept beside this module in `help/<command>.txt` (`scripts/render_cli_help.py` writes it;
`tests/cli/test_commands.py` checks it is what draccus renders now). `REBOOT_LIVE_HELP=1` renders it from the
installed registries instead (with the types of other installed plugins). Everything else runs the command
module's `main`. Only the standard library here.
"""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import dataclass
from importlib import resources

HELP_WIDTH = 100  # columns the stored help is rendered at (argparse reads $COLUMNS)
HELP_FLAGS = ("-h", "--help")


@dataclass(frozen=True)
class Command:
    """One console script: where its body and config live, and an invocation to show when a flag is
    refused."""

    module: str  # reboot_lerobot.cli.<module>, whose main() runs the command
    config: str  # the draccus config class's name in that module
    example: str


COMMANDS: dict[str, Command] = {
    "reboot-sim-rollout": Command("sim_rollout", "SimRolloutConfig",
                                  "reboot-sim-rollout --output_dir=outputs/sim_rollout --steps=60"),
    "reboot-record": Command("record", "RecordResetConfig",
                             "reboot-record --robot.type=reboot_hand_sim --dataset.root=outputs/reset_demos "
                             "--num_episodes=2"),
    "reboot-collect-goals": Command("collect_goals", "CollectGoalsConfig",
                                    "reboot-collect-goals --task=t_pipe --root=outputs/goals/t_pipe"),
    "reboot-train-reset": Command("train_reset", "TrainResetConfig",
                                  "reboot-train-reset --dataset.root=outputs/reset_demos --object=football "
                                  "--steps=2000"),
    "reboot-eval-reset": Command("eval_reset", "EvalResetConfig",
                                 "reboot-eval-reset --multi_object=outputs/reset_policies/multi_object "
                                 "--trials=10"),
    "reboot-train-vice": Command("train_vice", "TrainViceConfig",
                                 "reboot-train-vice --goal.root=outputs/goals/three_prong_pose_a "
                                 "--negatives='[{root: outputs/train/pose_a/replay}]' --steps=2000"),
    "reboot-freeze-rewards": Command("freeze_rewards", "FreezeConfig",
                                     "reboot-freeze-rewards --root=outputs/train/pose_a/replay "
                                     "--checkpoint=outputs/train/pose_a/vice"),
    "reboot-push": Command("push", "PushConfig",
                           "reboot-push --root=outputs/goals/t_pipe --repo_id=<user>/reboot_goals_t_pipe"),
    "reboot-rl-gym": Command("rl_gym", "GymTrainConfig", "reboot-rl-gym --env=Pendulum-v1 --steps=5000"),
    "reboot-calibrate-drop": Command("calibrate_drop", "CalibrateDropConfig",
                                     "reboot-calibrate-drop --output=outputs/drop_reference.npz --frames=40"),
    "reboot-train": Command("train", "RebootTrainConfig",
                            "reboot-train --task=three_prong_pose_a --reward.type=ground_truth "
                            "--output_dir=outputs/train/pose_a --total_env_steps=20000"),
    "reboot-demo": Command("demo", "DemoConfig", "reboot-demo --output_dir=outputs/demo"),
}


def help_path(name: str):
    """The stored `--help` text of a command (a Traversable inside the installed package)."""
    return resources.files("reboot_lerobot.cli").joinpath("help", f"{name}.txt")


def config_class(name: str) -> type:
    """The command's draccus config class (imports the command module, hence LeRobot and torch)."""
    command = COMMANDS[name]
    return getattr(importlib.import_module(f"reboot_lerobot.cli.{command.module}"), command.config)


def render_help(name: str) -> str:
    """What draccus prints for `<name> --help`, at HELP_WIDTH columns."""
    import contextlib
    import io

    import draccus

    out, columns = io.StringIO(), os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(HELP_WIDTH)
    try:
        with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
            draccus.parse(config_class(name), args=["--help"], prog=name)
    finally:
        if columns is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = columns
    return out.getvalue()


def launch(name: str) -> None:
    """Run the command `name`: the stored help for -h/--help, else its module's main()."""
    if any(arg in HELP_FLAGS for arg in sys.argv[1:]) and not os.environ.get("REBOOT_LIVE_HELP"):
        path = help_path(name)
        if path.is_file():
            sys.stdout.write(path.read_text(encoding="utf-8"))
            return
    importlib.import_module(f"reboot_lerobot.cli.{COMMANDS[name].module}").main()


def __getattr__(attr: str):
    """The [project.scripts] targets, `reboot_lerobot.cli.commands:<name less reboot-, - as _>`: a
    `main()`."""
    name = "reboot-" + attr.replace("_", "-")
    if name not in COMMANDS:
        raise AttributeError(f"module {__name__!r} has no attribute {attr!r}")

    def main() -> None:
        launch(name)

    main.__name__ = main.__qualname__ = attr
    main.__doc__ = f"`{name}`, e.g. {COMMANDS[name].example}"
    return main


__all__ = ["COMMANDS", "Command", "config_class", "launch", "render_help"]
