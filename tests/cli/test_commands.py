"""Every `reboot-*` console script: `--help` without importing torch (the stored text is what draccus renders
now), and a bad flag answered in one line that names the flag and shows an example (issue 28 item 5)."""

from __future__ import annotations

import dataclasses
import shlex
import subprocess
import sys
import tomllib
import typing
from pathlib import Path

import pytest

from reboot_lerobot.cli import commands
from reboot_lerobot.cli.commands import COMMANDS, config_class, help_path, launch, render_help

REPO = Path(__file__).resolve().parents[2]
NAMES = list(COMMANDS)


def test_every_console_script_goes_through_the_launcher() -> None:
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert set(scripts) == set(COMMANDS)
    for name, target in scripts.items():
        module, attr = target.split(":")
        assert module == "reboot_lerobot.cli.commands" and callable(getattr(commands, attr)), name


@pytest.mark.parametrize("name", NAMES)
def test_help_prints_without_importing_torch(name: str) -> None:
    # What the installed console script runs, in a fresh interpreter.
    code = (
        "import sys; from importlib.metadata import entry_points; "
        f"ep = entry_points(group='console_scripts')[{name!r}]; sys.argv = [{name!r}, '--help']; "
        "ep.load()(); "
        "print(sorted(m for m in ('torch', 'lerobot', 'mujoco') if m in sys.modules), file=sys.stderr)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stderr.strip().splitlines()[-1] == "[]", out.stderr  # nothing heavy was imported
    assert out.stdout.startswith(f"usage: {name} ") and "--config_path" in out.stdout


@pytest.mark.parametrize("name", NAMES)
def test_stored_help_is_what_draccus_renders_now(name: str) -> None:
    assert help_path(name).read_text(encoding="utf-8") == render_help(name), (
        f"{name}'s config changed: run `python scripts/render_cli_help.py` and commit "
        "reboot_lerobot/cli/help/"
    )


def _fields(name: str) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(config_class(name))}


@pytest.mark.parametrize("name", NAMES)
def test_the_example_uses_real_flags(name: str) -> None:
    flags = [
        arg.split("=")[0].removeprefix("--").split(".")[0] for arg in shlex.split(COMMANDS[name].example)[1:]
    ]
    assert flags and set(flags) <= set(_fields(name)), (name, flags)


def _refusal(name: str, argv: list[str], monkeypatch, capsys) -> str:
    monkeypatch.setattr(sys, "argv", [name, *argv])
    with pytest.raises(SystemExit) as info:
        launch(name)
    err = capsys.readouterr().err.strip().splitlines()
    assert info.value.code == 2 and len(err) == 1, err
    assert err[0].startswith(f"{name}: error: ") and f"(e.g. {COMMANDS[name].example})" in err[0], err[0]
    return err[0]


def _bad_value_case(name: str) -> tuple[str, str] | None:
    """A top-level int or float flag of the command and a value that is not a number."""
    hints = typing.get_type_hints(config_class(name))
    for field in _fields(name):
        if hints[field] in (int, float):
            return field, "abc"
    return None


@pytest.mark.parametrize("name", NAMES)
def test_a_bad_flag_is_one_line_naming_it(name: str, monkeypatch, capsys) -> None:
    required = [f"--{n}=x" for n, f in _fields(name).items()
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    line = _refusal(name, [*required, "--no_such_flag=1"], monkeypatch, capsys)
    assert "--no_such_flag=1" in line, line
    if (case := _bad_value_case(name)) is not None:
        field, value = case
        line = _refusal(name, [*required, f"--{field}={value}"], monkeypatch, capsys)
        assert f"--{field}:" in line and value in line, line
    if required:
        line = _refusal(name, [], monkeypatch, capsys)
        assert line.split("error: missing ")[1].startswith(required[0].split("=")[0]), line


def test_a_choice_field_without_its_type_names_the_flag(monkeypatch, capsys) -> None:
    line = _refusal("reboot-record", ["--robot.seed=1.5"], monkeypatch, capsys)
    assert "--robot.seed needs --robot.type" in line, line


def test_a_missing_dataset_root_is_one_line(tmp_path: Path, monkeypatch, capsys) -> None:
    missing = tmp_path / "no_demos"
    monkeypatch.setattr(sys, "argv", ["reboot-train-reset", f"--dataset.root={missing}",
                                      f"--output_dir={tmp_path / 'out'}"])
    with pytest.raises(SystemExit) as info:
        launch("reboot-train-reset")
    err = capsys.readouterr().err.strip().splitlines()
    assert info.value.code == 2 and len(err) == 1 and f"--dataset.root={missing}" in err[0], err
    assert "e.g. reboot-record" in err[0] and not (tmp_path / "out").exists()
