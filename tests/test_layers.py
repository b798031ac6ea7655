"""The import graph only points down the layers (scripts/check_layers.py; docs/interfaces.md, "Layers")."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _checker():
    spec = importlib.util.spec_from_file_location("check_layers", REPO / "scripts" / "check_layers.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("check_layers", module)  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_no_upward_imports():
    edges = _checker().upward_edges()
    assert not edges, "upward imports:\n" + "\n".join(map(str, edges))


def test_checker_sees_lazy_and_relative_imports(tmp_path):
    check = _checker()
    src = tmp_path / "m.py"
    src.write_text(
        "import importlib\n\ndef f():\n    from reboot_lerobot.loop import autonomous\n"
        '    from ..learner import buffer\n    importlib.import_module("reboot_lerobot.cli.train")\n'
    )
    found = {t for _, t in check.imported_modules(src, "reboot_lerobot.data.m")}
    assert {"reboot_lerobot.loop", "reboot_lerobot.learner", "reboot_lerobot.learner.buffer",
            "reboot_lerobot.cli.train"} <= found
