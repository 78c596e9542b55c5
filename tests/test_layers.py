"""The source tree is the architecture: layers, no import cycle, small files.

Every import of every module (module level and inside functions) is read with ``ast``;
the checks fail on a new cycle, an import of a higher layer or a file over 800 lines
(400 in the explorer, ``app/``, whose function-level imports must also say why they are
lazy).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "smap_core"
APP = ROOT / "app"
RANK = {"errors": 0, "_version": 0, "resources": 0, "arith": 1, "robot": 2, "maps": 3, "engine": 4, "certify": 5, "cli": 6}
"""Layer of each top-level part of ``smap_core``: a module imports only its own layer or lower."""
APP_RANK = {"logic": 1, "jobs": 2, "scene": 2, "review": 3, "gui": 4}
"""Layer of each folder of ``app``; its top-level modules (``session``, ``server``, ``latency``,
``__main__``) are above them all (docs/architecture.md)."""
APP_TOP = 5
VISER_FREE = ("logic", "jobs")
"""The explorer's parts that never import viser (tested without a browser)."""
LINE_LIMITS = {"smap_core": 800, "app": 400}


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in PKG.rglob("*.py")}
APP_MODULES = {_module_name(p): p for p in APP.rglob("*.py")}


def _imports(path: Path, modules: dict[str, Path] = MODULES, top: str = "smap_core") -> set[str]:
    """Modules of ``modules`` (package ``top``) imported by ``path`` (``from pkg import mod`` counts as ``pkg.mod``)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == top}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == top:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in modules else node.module)
    return {m for m in out if m in modules}


GRAPH = {m: _imports(p) for m, p in MODULES.items()}
APP_GRAPH = {m: _imports(p, APP_MODULES, "app") for m, p in APP_MODULES.items()}


def _layer(module: str) -> int | None:
    parts = module.split(".")
    return RANK.get(parts[1]) if len(parts) > 1 else None


def test_the_graph_is_read() -> None:
    assert "smap_core.arith.rounding" in GRAPH["smap_core.arith.interval"]
    assert "smap_core.robot.dynamics" in GRAPH["smap_core.engine.certificates"]
    assert {"arith", "robot", "maps", "engine", "cli"} <= {m.split(".")[1] for m in MODULES if "." in m}


def _find_cycle(graph: dict[str, set[str]], top: str) -> list[str] | None:
    """An import cycle of ``graph`` (its modules in order, the first repeated at the end), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if n == top or n == m:
                continue
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state and (found := visit(n)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and m != top and (found := visit(m)):
            return found
    return None


def test_no_import_cycle() -> None:
    cycle = _find_cycle(GRAPH, "smap_core")
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_the_cycle_finder_finds_a_cycle() -> None:
    graph = {"p": set(), "p.a": {"p.b"}, "p.b": {"p.c"}, "p.c": {"p.a"}, "p.d": {"p", "p.a"}}
    assert _find_cycle(graph, "p") == ["p.a", "p.b", "p.c", "p.a"]
    assert _find_cycle({"p.a": {"p.b", "p"}, "p.b": set(), "p": {"p.a"}}, "p") is None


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


@pytest.mark.parametrize("folder", sorted(LINE_LIMITS))
def test_no_source_file_over_its_line_limit(folder: str) -> None:
    limit = LINE_LIMITS[folder]
    long = {str(p.relative_to(ROOT)): n for p in (ROOT / folder).rglob("*.py") if (n := len(p.read_text().splitlines())) > limit}
    assert not long, f"over {limit} lines: {long}"


# --------------------------------------------------------------------------- the explorer


def _app_layer(module: str) -> int:
    parts = module.split(".")
    return APP_RANK.get(parts[1], APP_TOP) if len(parts) > 2 else APP_TOP


def test_the_app_graph_is_read() -> None:
    assert "app.logic.slicing" in APP_GRAPH["app.scene.map_view"]
    assert "app.session" in APP_GRAPH["app.server"]
    assert {"logic", "jobs", "scene", "review", "gui"} <= {m.split(".")[1] for m in APP_MODULES if m.count(".") >= 2}
    assert set(APP_RANK) == {p.name for p in APP.iterdir() if (p / "__init__.py").is_file()}, \
        "every folder of app/ has a layer in APP_RANK"


def test_app_has_no_import_cycle() -> None:
    cycle = _find_cycle(APP_GRAPH, "app")
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_each_app_layer_imports_only_layers_below() -> None:
    bad = [f"{m} -> {d}" for m, deps in APP_GRAPH.items() for d in deps
           if d == "app" or (_app_layer(d) > _app_layer(m)) or (_app_layer(d) == _app_layer(m) < APP_TOP
                                                                 and d.split(".")[1] != m.split(".")[1])]
    assert not bad, bad


@pytest.mark.parametrize("part", VISER_FREE)
def test_the_app_logic_and_jobs_never_import_viser(part: str) -> None:
    for p in (APP / part).rglob("*.py"):
        assert "viser" not in _top_names(p), p


def _top_names(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    return names | {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}


def test_the_app_holds_no_test_benchmark_or_screenshot_helpers() -> None:
    names = {p.stem for p in APP.rglob("*.py")}
    assert not names & {"testing", "bench", "screenshots"}, names & {"testing", "bench", "screenshots"}
    for m, p in APP_MODULES.items():
        assert not _top_names(p) & {"playwright", "pytest", "helpers"}, m


def test_app_function_level_imports_say_why_they_are_lazy() -> None:
    """An import inside a function is there to keep start-up light, and its line says so (``# lazy: ...``)."""
    bad = []
    for m, p in APP_MODULES.items():
        lines = p.read_text().splitlines()
        for fn in ast.walk(ast.parse(p.read_text())):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):
                    if isinstance(node, (ast.Import, ast.ImportFrom)) and "# lazy" not in lines[node.lineno - 1]:
                        bad.append(f"{p.relative_to(ROOT)}:{node.lineno}: {lines[node.lineno - 1].strip()}")
    assert not bad, bad


def test_every_app_module_named_outside_the_package_exists() -> None:
    """Tests, benchmarks and scripts import ``app`` modules that exist (a stale name could be found
    elsewhere on the path, e.g. by an editable install of another checkout, and hide the move)."""
    named = set()
    for folder in ("tests", "benchmarks", "scripts"):
        for p in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(p.read_text())):
                if isinstance(node, ast.Import):
                    named |= {(a.name, p) for a in node.names if a.name.split(".")[0] == "app"}
                elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "app":
                    named.add((node.module, p))
        for p in (ROOT / folder).rglob("*.sh"):
            named |= {(m, p) for m in re.findall(r"\b(?:from|import) (app(?:\.\w+)*)", p.read_text())}
    missing = sorted(f"{p.relative_to(ROOT)}: {m}" for m, p in named if m not in APP_MODULES)
    assert named and not missing, missing
