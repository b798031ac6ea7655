"""A wheel per distribution (the toolkit and each plugin) that installs and works alone (issue 28 item 4).

The wheels are built without build isolation (setuptools is in the lock; no index is reached) and installed
with `--no-deps --no-index` into a fresh venv that sees the already installed dependencies through a `.pth`
line (a plain path: the editable installs' own `.pth` finders there are not run, so only the wheels provide
our packages). In it: the modules come from the wheels, a dataset is written with its card (the templates are
package data), every plugin registers its LeRobot type through stock discovery, and a console script answers
`--help`.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DISTRIBUTIONS = {  # source folder -> what its wheel must hold besides code
    ".": ["reboot_lerobot/datasets_cards/replay.md.j2", "reboot_lerobot/datasets_cards/_common.md.j2",
          "reboot_lerobot/cli/help/reboot-train.txt"],
    "policies/lerobot_policy_rlpd": [],
    "policies/lerobot_policy_vice": [],
    "policies/lerobot_policy_resetbc": [],
    "plugins/lerobot_robot_reboot_hand": [],
    "plugins/lerobot_teleoperator_reboot_spacemouse": [],
    "plugins/lerobot_env_reboot_hand": [],
}
UV = Path(sys.executable).parent / "uv"
# What a root wheel is built from (a copy: an in-tree build leaves build/, whose stale files reach later
# wheels)
ROOT_FILES = ("pyproject.toml", "README.md", "LICENSE", "reboot_lerobot")
SKIP = shutil.ignore_patterns("build", "*.egg-info", "__pycache__")

CHECK = textwrap.dedent('''
    import sys, numpy as np
    prefix = sys.argv[1]
    import reboot_lerobot
    assert reboot_lerobot.__file__.startswith(prefix), reboot_lerobot.__file__
    from reboot_lerobot.data import EpisodeWriter, schemas
    feats = schemas.goal_features(16)
    with EpisodeWriter(sys.argv[2], "local/g", feats, background=False,
                       reboot_meta={"kind": "goal_images", "task": "football"}) as w:
        for _ in range(2):
            w.add_frame({k: np.zeros(f["shape"], f["dtype"] if f["dtype"] not in ("image", "video") else np.uint8)
                         for k, f in feats.items()} | {"task": "football"})
        w.save_episode()
    card = open(sys.argv[2] + "/README.md").read()
    assert "REBOOT" in card and "football" in card, card[:400]
    from lerobot.utils.import_utils import register_third_party_plugins
    register_third_party_plugins()
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.configs.rewards import RewardModelConfig
    from lerobot.envs.configs import EnvConfig
    from lerobot.robots import RobotConfig
    from lerobot.teleoperators import TeleoperatorConfig
    import importlib
    for name in ("lerobot_policy_rlpd", "lerobot_policy_vice", "lerobot_policy_resetbc", "lerobot_robot_reboot_hand",
                 "lerobot_teleoperator_reboot_spacemouse", "lerobot_env_reboot_hand"):
        module = importlib.import_module(name)
        assert module.__file__.startswith(prefix), module.__file__
    for registry, name in ((PreTrainedConfig, "rlpd"), (RewardModelConfig, "vice"), (PreTrainedConfig, "resetbc"),
                           (RobotConfig, "reboot_hand_sim"), (TeleoperatorConfig, "reboot_spacemouse"),
                           (EnvConfig, "reboot_hand")):
        registry.get_choice_class(name)
    print("ok")
''')  # noqa: E501


@pytest.fixture(scope="module")
def wheels(tmp_path_factory) -> dict[str, Path]:
    assert UV.is_file(), f"{UV} is missing: uv is part of the test extra; run make install"
    out = tmp_path_factory.mktemp("wheels")
    built: dict[str, Path] = {}
    for source in DISTRIBUTIONS:
        copy = tmp_path_factory.mktemp("src") / Path(source).resolve().name
        if source == ".":
            copy.mkdir()
            for name in ROOT_FILES:
                src = REPO / name
                (
                    shutil.copytree(src, copy / name, ignore=SKIP)
                    if src.is_dir()
                    else shutil.copy(src, copy / name)
                )
        else:
            shutil.copytree(REPO / source, copy, ignore=SKIP)
        before = set(out.glob("*.whl"))
        subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                        "--no-index", "-w", str(out), str(copy)], check=True, timeout=300)
        (wheel,) = set(out.glob("*.whl")) - before
        built[source] = wheel
    return built


def test_each_wheel_holds_its_package_and_data(wheels: dict[str, Path]) -> None:
    for source, wheel in wheels.items():
        names = zipfile.ZipFile(wheel).namelist()
        package = "reboot_lerobot" if source == "." else Path(source).name
        assert f"{package}/__init__.py" in names, (wheel.name, names[:20])
        missing = [f for f in DISTRIBUTIONS[source] if f not in names]
        assert not missing, (wheel.name, missing)
    names = zipfile.ZipFile(wheels["."]).namelist()
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    scripts = zipfile.ZipFile(wheels["."]).read(entry_points).decode()
    assert "reboot-train = reboot_lerobot.cli.commands:train" in scripts


def test_the_wheels_install_and_work_alone(wheels: dict[str, Path], tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    subprocess.run([str(UV), "venv", "-q", "--python", sys.executable, str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    site = Path(
        subprocess.run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    )
    (site / "zz_installed_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([str(UV), "pip", "install", "-q", "--python", str(python), "--no-deps", "--no-index",
                    *map(str, wheels.values())], check=True, timeout=300)
    out = subprocess.run([str(python), "-c", CHECK, str(venv), str(tmp_path / "goals")], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-3000:]
    script = venv / "bin" / "reboot-push"
    helped = subprocess.run([str(script), "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert helped.returncode == 0 and helped.stdout.startswith("usage: reboot-push"), helped.stderr
    shutil.rmtree(venv)
