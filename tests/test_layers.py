"""The source tree is the architecture: layers, no import cycle, small files.

Every import of every module (module level and inside functions) is read with ``ast``;
the checks fail on a new cycle, an import of a higher layer or a file over 800 lines.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "smap_core"
RANK = {"errors": 0, "_version": 0, "resources": 0, "arith": 1, "robot": 2, "maps": 3, "engine": 4, "certify": 5, "cli": 6}
"""Layer of each top-level part of ``smap_core``: a module imports only its own layer or lower."""


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in PKG.rglob("*.py")}


def _imports(path: Path) -> set[str]:
    """smap_core modules imported by ``path`` (``from pkg import mod`` counts as ``pkg.mod``)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("smap_core")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("smap_core"):
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in MODULES else node.module)
    return {m for m in out if m in MODULES}


GRAPH = {m: _imports(p) for m, p in MODULES.items()}


def _layer(module: str) -> int | None:
    parts = module.split(".")
    return RANK.get(parts[1]) if len(parts) > 1 else None


def test_the_graph_is_read() -> None:
    assert "smap_core.arith.rounding" in GRAPH["smap_core.arith.interval"]
    assert "smap_core.robot.dynamics" in GRAPH["smap_core.engine.certificates"]
    assert {"arith", "robot", "maps", "engine", "cli"} <= {m.split(".")[1] for m in MODULES if "." in m}


def test_no_import_cycle() -> None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(GRAPH[m]):
            if n == "smap_core" or n == m:
                continue
            if state.get(n) == 1:
                cycle = stack[stack.index(n):] + [n]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state and m != "smap_core":
            visit(m)


def test_each_layer_imports_only_layers_below() -> None:
    bad = []
    for m, deps in GRAPH.items():
        lm = _layer(m)
        if lm is None:
            continue
        for d in deps:
            ld = _layer(d)
            if d == "smap_core" or (ld is not None and ld > lm):
                bad.append(f"{m} -> {d}")
    assert not bad, bad


def test_the_library_never_imports_the_app_or_viser() -> None:
    for m, p in MODULES.items():
        tree = ast.parse(p.read_text())
        names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert not names & {"app", "viser"}, m


@pytest.mark.parametrize("folder", ["smap_core", "app"])
def test_no_source_file_over_800_lines(folder: str) -> None:
    long = {str(p.relative_to(ROOT)): n for p in (ROOT / folder).rglob("*.py") if (n := len(p.read_text().splitlines())) > 800}
    assert not long, long
