"""The committed lock (requirements/lock.txt) agrees with the ranges in pyproject.toml and the plugins', pins
every package exactly, and is what `make lock` would write (docs/dependencies.md)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from reboot_lerobot.provenance import lock_pins

REPO = Path(__file__).resolve().parents[1]
LOCK = REPO / "requirements" / "lock.txt"
LOCK_IN = REPO / "requirements" / "lock.in"
# The platform the lock is installed on by `make` (the project's machines and CI).
ENV = {"sys_platform": "linux", "platform_machine": "x86_64", "platform_system": "Linux", "os_name": "posix",
       "python_version": "3.12", "python_full_version": "3.12.1", "implementation_name": "cpython",
       "platform_python_implementation": "CPython"}


def _locked_projects() -> list[tuple[Path, set[str]]]:
    """The local projects lock.in installs, each with the extras it asks for."""
    out = []
    for line in LOCK_IN.read_text().splitlines():
        m = re.match(r"^-e\s+(\S+?)(?:\[([\w,-]+)\])?\s*$", line.strip())
        if m:
            out.append((REPO / m.group(1), set(filter(None, (m.group(2) or "").split(",")))))
    return out


def _requirements(project: Path, extras: set[str]) -> list[Requirement]:
    meta = tomllib.loads((project / "pyproject.toml").read_text())["project"]
    name = canonicalize_name(meta["name"])
    reqs, todo, seen = [Requirement(r) for r in meta.get("dependencies", [])], list(extras), set()
    while todo:
        extra = todo.pop()
        if extra in seen:
            continue
        seen.add(extra)
        for r in map(Requirement, meta.get("optional-dependencies", {}).get(extra, [])):
            if canonicalize_name(r.name) == name:  # a self-reference: reboot-lerobot[hardware,...]
                todo.extend(r.extras)
            else:
                reqs.append(r)
    return reqs


def test_every_requirement_is_locked_inside_its_range() -> None:
    pins = {canonicalize_name(k): v for k, v in lock_pins(LOCK).items()}
    local = {canonicalize_name(tomllib.loads((p / "pyproject.toml").read_text())["project"]["name"])
             for p, _ in _locked_projects()}
    checked = 0
    for project, extras in _locked_projects():
        for req in _requirements(project, extras):
            name = canonicalize_name(req.name)
            if name in local or (req.marker is not None and not req.marker.evaluate({**ENV, "extra": ""})):
                continue
            assert name in pins, f"{project.name}: {req} is not in {LOCK.name}; run `make lock`"
            assert req.specifier.contains(pins[name], prereleases=True), (
                f"{project.name}: {req} but {LOCK.name} pins {name}=={pins[name]}; run `make lock`")
            checked += 1
    assert checked > 20


def test_the_lock_pins_every_package_exactly() -> None:
    for line in LOCK.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        assert line.startswith("-e ") or re.match(r"^[A-Za-z0-9._-]+==[^\s;]+( ;.*)?$", line), line


def test_the_lock_is_what_make_lock_writes() -> None:
    """The header names the command; the Makefile's `lock` target runs the same one (with --upgrade)."""
    header = LOCK.read_text().splitlines()[1].strip("# ").strip()
    makefile = (REPO / "Makefile").read_text()
    target = re.search(r"^lock:.*\n(?:\t.*\n)+", makefile, re.M).group(0)
    for flag in header.split()[3:]:  # after "uv pip compile"
        assert flag in target or flag.startswith("$") or flag == LOCK.relative_to(REPO).as_posix(), flag
    assert "requirements/lock.in" in header and "--universal" in header


def test_lock_in_installs_every_plugin_the_makefile_lists() -> None:
    makefile = (REPO / "Makefile").read_text()
    plugins = (
        re.search(r"^PLUGINS := (.*?)\n(?!\s)", makefile, re.M | re.S).group(1).replace("\\", " ").split()
    )
    locked = {p.relative_to(REPO).as_posix() for p, _ in _locked_projects()}
    assert set(plugins) <= locked and "." in locked


def test_every_local_project_is_in_the_lock_and_uv_is_the_makefiles() -> None:
    """A lock.in project missing from the lock would install none of its dependencies; a uv pin other than the
    Makefile's would make every install swap uv back and forth."""
    lines = {line.strip() for line in LOCK.read_text().splitlines()}
    for project, _ in _locked_projects():
        rel = project.relative_to(REPO).as_posix()
        assert f"-e {'.' if rel == '.' else './' + rel}" in lines, f"{rel} is in lock.in but not in the lock"
    uv_version = re.search(r"^UV_VERSION := (\S+)$", (REPO / "Makefile").read_text(), re.M).group(1)
    assert lock_pins(LOCK)["uv"] == uv_version
