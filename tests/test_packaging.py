"""A plain install works: every package and shipped file is in the wheel, found there.

The full check (build the wheel, install it in a fresh venv, run ``smap`` from another
folder) is scripts/wheel_smoke.sh, run by CI; these tests check the pieces fast.
"""

from __future__ import annotations

import fnmatch
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import smap_core.resources as resources

ROOT = Path(__file__).resolve().parents[1]
CONFIG = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def _package_dir(pkg: str) -> Path:
    """Where setuptools takes package ``pkg`` from (its ``package-dir`` mapping)."""
    mapping = CONFIG.get("package-dir", {})
    parts = pkg.split(".")
    for i in range(len(parts), 0, -1):
        head = ".".join(parts[:i])
        if head in mapping:
            return ROOT / mapping[head] / Path(*parts[i:])
    return ROOT / Path(*parts)


def test_every_python_package_is_listed() -> None:
    found = {".".join(p.parent.relative_to(ROOT).parts) for top in ("smap_core", "app") for p in (ROOT / top).rglob("__init__.py")}
    missing = found - set(CONFIG["packages"])
    assert not missing, f"add these packages to [tool.setuptools] packages in pyproject.toml: {sorted(missing)}"


def test_every_shipped_file_is_package_data() -> None:
    """Each file of assets/ and data/ falls in a listed package and matches its globs."""
    data = CONFIG["package-data"]
    shipped = {f for folder in ("assets", "data") for f in (ROOT / folder).rglob("*") if f.is_file() and "__pycache__" not in f.parts}
    assert any(f.suffix == ".h5" for f in shipped) and any(f.parent.name == "robots" for f in shipped)
    covered = set()
    for pkg in CONFIG["packages"]:
        where = _package_dir(pkg)
        for pattern in data.get(pkg, []):
            covered |= {f for f in shipped if f.parent == where and fnmatch.fnmatch(f.name, pattern)}
    assert shipped - covered == set(), f"not in the wheel: {sorted(str(f.relative_to(ROOT)) for f in shipped - covered)}"


def test_source_tree_lookup() -> None:
    assert resources.shipped("assets") == ROOT / "assets"
    assert resources.shipped("data") == ROOT / "data"
    with pytest.raises(ValueError, match="expected 'assets' or 'data'"):
        resources.shipped("robots")  # type: ignore[arg-type]


def test_installed_layout_is_found_from_another_folder(tmp_path: Path) -> None:
    """The wheel's layout (assets and data inside the package), run far from the source tree."""
    site = tmp_path / "site"
    ignore = shutil.ignore_patterns("__pycache__")
    shutil.copytree(ROOT / "smap_core", site / "smap_core", ignore=ignore)
    shutil.copytree(ROOT / "app", site / "app", ignore=ignore)
    shutil.copytree(ROOT / "assets", site / "smap_core" / "assets", ignore=ignore)
    shutil.copytree(ROOT / "data", site / "smap_core" / "data", ignore=ignore)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site)}
    code = ("import smap_core.robot.model as m, smap_core.engine.scenario as s, app.logic.maps as a\n"
            "print(m.PRESETS_DIR); print(s.SCENARIOS_DIR); print(a.default_map_path())\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=elsewhere, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    presets, scenarios, default_map = map(Path, out.stdout.split())
    assert presets == site / "smap_core" / "assets" / "robots"
    assert scenarios == site / "smap_core" / "assets" / "scenarios"
    assert default_map == site / "smap_core" / "data" / "spatial6.h5"
    info = subprocess.run([sys.executable, "-m", "smap_core.cli", "info", "spatial6"], cwd=elsewhere, env=env,
                          capture_output=True, text=True, timeout=120)
    assert info.returncode == 0 and "spatial6" in info.stdout, info.stderr[-2000:]
