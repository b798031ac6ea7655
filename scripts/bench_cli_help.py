"""Wall time of `<command> --help` for every `reboot-*` console script (issue 28 item 5: under 2 s each).

Each runs in a fresh interpreter, as a user types it; the best of `--repeat` runs is printed. The tests check
that --help imports neither torch nor LeRobot (tests/cli/test_commands.py); the seconds are measured here
only.

    python scripts/bench_cli_help.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from pathlib import Path

from reboot_lerobot.cli.commands import COMMANDS


def help_seconds(name: str, repeat: int) -> float:
    exe = shutil.which(name) or str(Path(sys.executable).parent / name)
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        subprocess.run([exe, "--help"], check=True, stdout=subprocess.DEVNULL)
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    for name in COMMANDS:
        print(f"{name:24s} {help_seconds(name, args.repeat):6.2f} s")


if __name__ == "__main__":
    main()
