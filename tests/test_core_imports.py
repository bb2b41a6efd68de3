"""The core's import graph (from the source, AST-based) has no circles and follows the layers of
docs/architecture.md: every module is in the table, and imports only its own or lower layers."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "core"


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted((CORE / "gentlegrasp").rglob("*.py")):
        parts = p.relative_to(CORE).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def import_graph(mods: dict[str, Path] | None = None) -> dict[str, set[str]]:
    """{module: core modules it imports} over every import statement (top-level or in a
    function). ``from pkg import name`` depends on ``pkg.name`` when that is a module, else on
    ``pkg``."""
    mods = _modules() if mods is None else mods
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                for a in node.names:
                    sub = f"{mod}.{a.name}"
                    if sub in mods:
                        deps.add(sub)
                    elif mod in mods:
                        deps.add(mod)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name in mods)
        graph[name] = deps - {name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle as [a, b, ..., a], or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(u: str) -> list[str] | None:
        state[u] = 1
        stack.append(u)
        for v in sorted(graph.get(u, ())):
            if state.get(v) == 1:
                return stack[stack.index(v) :] + [v]
            if v not in state and (c := visit(v)):
                return c
        stack.pop()
        state[u] = 2
        return None

    for u in sorted(graph):
        if u not in state and (c := visit(u)):
            return c
    return None


def documented_layers() -> list[tuple[int, list[str]]]:
    """(layer, module patterns) from the table in docs/architecture.md."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    rows = []
    for line in text.splitlines():
        m = re.match(r"^\|\s*(\d+)\s*\|(.*?)\|", line)
        if m:
            rows.append((int(m.group(1)), re.findall(r"`([\w.*]+)`", m.group(2))))
    return rows


def layer_of(name: str, rows: list[tuple[int, list[str]]]) -> int | None:
    exact = [lay for lay, pats in rows if name in pats]
    if exact:
        return exact[0]
    for lay, pats in rows:
        for p in pats:
            if p.endswith(".*") and (name.startswith(p[:-1]) or name == p[:-2]):
                return lay
    return None


def test_the_graph_sees_imports():
    g = import_graph()
    # sanity: the parser finds known edges of every import form
    assert "gentlegrasp.validation" in g["gentlegrasp.plugins"]  # from .validation import x
    assert "gentlegrasp.world.robot" in g["gentlegrasp.world.urdf"]  # from . import robot as rb
    assert "gentlegrasp.plugins" in g["gentlegrasp.config"]  # a function-level import
    assert "gentlegrasp.world.catalog" in g["gentlegrasp.world.scene"]


def test_no_import_circles():
    assert find_cycle(import_graph()) is None


def test_cycle_finder_finds_a_planted_circle():
    g = import_graph()
    g["gentlegrasp.validation"] = g["gentlegrasp.validation"] | {"gentlegrasp.config"}
    c = find_cycle(g)
    assert c is not None and c[0] == c[-1] and "gentlegrasp.config" in c


def test_every_module_is_in_the_documented_layers_and_imports_downwards():
    rows = documented_layers()
    assert len(rows) >= 6
    g = import_graph()
    missing = [m for m in g if layer_of(m, rows) is None]
    assert not missing, f"add these modules to the table in docs/architecture.md: {missing}"
    upward = [
        f"{m} (layer {layer_of(m, rows)}) imports {d} (layer {layer_of(d, rows)})"
        for m, deps in g.items()
        for d in sorted(deps)
        if layer_of(d, rows) > layer_of(m, rows)
    ]
    assert not upward, "\n".join(upward)
