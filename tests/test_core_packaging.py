"""The bundled plugins are entry points like any third-party plugin; the core never imports one."""

from __future__ import annotations

import ast
import importlib.metadata as md
from pathlib import Path

CORE = Path(__file__).parent.parent / "core" / "gentlegrasp"
BUNDLED = {
    "pix2pix": "gentlegrasp_pix2pix.plugin",
    "fge": "gentlegrasp_fge.plugin",
    "pybullet": "gentlegrasp_pybullet.plugin",
    "mujoco": "gentlegrasp_mujoco.plugin",
}


def test_bundled_plugins_are_entry_points():
    eps = {ep.name: ep.value for ep in md.entry_points(group="gentlegrasp")}
    for name, module in BUNDLED.items():
        assert eps.get(name) == module


def test_core_never_imports_a_plugin_package():
    offenders = []
    for path in CORE.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            offenders += [
                f"{path.name}: {n}" for n in names if n.split(".")[0].startswith("gentlegrasp_")
            ]
    assert not offenders, offenders


def test_plugins_do_not_import_each_other():
    root = CORE.parent.parent / "plugins"
    for pkg_dir in root.glob("*/gentlegrasp_*"):
        own = pkg_dir.name
        for path in pkg_dir.rglob("*.py"):
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                mods = []
                if isinstance(node, ast.Import):
                    mods = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    mods = [node.module]
                for m in mods:
                    top = m.split(".")[0]
                    assert not (top.startswith("gentlegrasp_") and top != own), (
                        f"{path}: imports {m}"
                    )
