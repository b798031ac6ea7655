"""Write the stored `--help` text of every `reboot-*` command (reboot_lerobot/cli/help/<command>.txt).

The launcher (`reboot_lerobot/cli/commands.py`) prints these instead of importing LeRobot and torch for
`--help`; `tests/cli/test_commands.py` fails when one differs from what draccus renders now. Rerun after
changing a command's config (a field, a default, a docstring, a registered type):

    python scripts/render_cli_help.py          # rewrites the files; prints the ones that changed
"""

from __future__ import annotations

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from reboot_lerobot.cli.commands import COMMANDS, help_path, render_help  # noqa: E402


def main() -> None:
    for name in COMMANDS:
        path, text = help_path(name), render_help(name)
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            # a Traversable of an editable install is a Path
            with open(str(path), "w", encoding="utf-8") as f:
                f.write(text)
            print(f"wrote {path}")


if __name__ == "__main__":
    main()
