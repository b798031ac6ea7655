"""Check that the toolkit's packages only import downward (docs/interfaces.md, "Layers").

Every import in every module is read with `ast`, including imports inside functions and `TYPE_CHECKING` blocks
and module names given to `importlib.import_module` as string constants, so that a lazy import cannot hide an
upward edge. A package may import its own modules, the base modules and any package in a lower layer; packages
that share a layer (rewards, reset) may not import each other. The policy plugins under `policies/` depend on
LeRobot only and may not import `reboot_lerobot` at all.

    python scripts/check_layers.py        # prints each upward edge; exit status 1 if there is one
"""

from __future__ import annotations

import ast
import re
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ROOT = "reboot_lerobot"

# Lowest first. A name is a subpackage or a top-level module of reboot_lerobot.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("hand",),  # the robot's constants, features, joint limits and the real hand's driver
    ("tasks",),  # goal axes, symmetry, tolerance, drop rule, ground-truth reward
    ("sim",),  # MJCF built from the hand's constants, the simulator, Gymnasium envs, the sim robot
    ("teleop",),  # SpaceMouse, scripted pick-up expert
    ("data",),  # LeRobot datasets: schemas, writers, readers, priors, goals, frozen rewards, cards, Hub
    ("rewards", "reset"),  # VICE training and inference; reset-policy training and the 80/20 mixture
    ("learner",),  # the RLPD learner, buffers and the Gymnasium trainer
    # REBOOT's Algorithm 1: episode, reset/reward sources, checkpoints, remote, metrics, experiments
    ("loop",),
    ("cli",),  # the reboot-* commands
)
# reboot_lerobot/__init__.py (headless GL defaults), random streams, field/finiteness checks, kill points for
# tests, progress bars, what a report ran on, rate intervals, the error types: usable from every layer.
BASE = ("", "seeding", "checks", "failpoints", "progress", "provenance", "rates", "errors")
PLUGIN_DIR = "policies"

_MODULE_RE = re.compile(rf"^{ROOT}(\.\w+)+$")


@dataclass(frozen=True)
class Edge:
    path: Path
    line: int
    source: str
    target: str

    def __str__(self) -> str:
        return f"{self.path.relative_to(REPO)}:{self.line}: {self.source} imports {self.target}"


def layer_of(part: str) -> int | None:
    for i, names in enumerate(LAYERS):
        if part in names:
            return i
    return None


def _module_name(path: Path, base: Path) -> str:
    rel = path.relative_to(base).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imported_modules(path: Path, module: str) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the file, wherever it sits."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    package = module if is_pkg else module.rpartition(".")[0]
    docstrings = {
        id(n.body[0].value)
        for n in ast.walk(tree)
        if isinstance(n, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
        and n.body
        and isinstance(n.body[0], ast.Expr)
        and isinstance(n.body[0].value, ast.Constant)
    }
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.append((node.lineno, name))
            if node.module is None or node.level:
                # `from . import x` / `from .pkg import x`: x may be a submodule
                out += [(node.lineno, f"{name}.{a.name}") for a in node.names]
        elif (isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings
              and _MODULE_RE.match(node.value)):
            # importlib.import_module("reboot_lerobot....") and the like
            out.append((node.lineno, node.value))
    return out


def _part(name: str) -> str | None:
    """The reboot_lerobot subpackage or top-level module a module name belongs to ('' = the package
    itself)."""
    if name == ROOT:
        return ""
    if not name.startswith(ROOT + "."):
        return None
    return name.split(".")[1]


def upward_edges() -> list[Edge]:
    edges: list[Edge] = []
    for path in sorted((REPO / ROOT).rglob("*.py")):
        module = _module_name(path, REPO)
        src = _part(module)
        src_layer = layer_of(src)
        if src not in BASE and src_layer is None:
            edges.append(Edge(path, 1, module, "(a package in no layer: add it to LAYERS)"))
            continue
        for line, target in imported_modules(path, module):
            dst = _part(target)
            if dst is None or dst == src or dst in BASE:
                continue
            dst_layer = layer_of(dst)
            if src in BASE or dst_layer is None or dst_layer >= src_layer:
                edges.append(Edge(path, line, module, target))
    for path in sorted((REPO / PLUGIN_DIR).glob("*/*/*.py")):
        module = _module_name(path, path.parents[1])
        for line, target in imported_modules(path, module):
            if _part(target) is not None:
                edges.append(Edge(path, line, module, target))
    return edges


def main() -> int:
    edges = upward_edges()
    for edge in edges:
        print(edge)
    layers = " < ".join("/".join(names) for names in LAYERS)
    print(f"{len(edges)} upward import(s); layers: {layers}" if edges else f"no upward imports ({layers})")
    return 1 if edges else 0


if __name__ == "__main__":
    sys.exit(main())
