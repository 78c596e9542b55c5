"""Start-up: a command that reads a map loads neither the engine nor its compiled kernels;
``smap warm`` fills numba's cache so that the first search compiles nothing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

_PROBE = """
import sys
from smap_core.cli import main
main(sys.argv[1:])
heavy = sorted(m for m in sys.modules if m.startswith(("smap_core.engine.certificates", "smap_core.engine.compute",
               "smap_core.arith.tm_kernels", "smap_core.arith.taylor", "smap_core.maps.planner", "pinocchio", "dask")))
print("HEAVY", ",".join(heavy))
"""


def _run(*argv: str, env: dict | None = None) -> subprocess.CompletedProcess:
    full = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.run([sys.executable, "-c", _PROBE, *argv], capture_output=True, text=True, env=full, cwd=ROOT, timeout=300)


def test_info_of_a_map_imports_no_engine():
    out = _run("info", str(ROOT / "data" / "planar3.h5"))
    assert out.returncode == 0, out.stderr
    assert "boxes" in out.stdout
    heavy = out.stdout.strip().splitlines()[-1]
    assert heavy == "HEAVY", f"`smap info MAP` imported {heavy[6:]}"


def test_lazy_public_names():
    import smap_core

    assert callable(smap_core.compute_map) and callable(smap_core.load_map) and smap_core.SMap.__name__ == "SMap"
    assert {"compute_map", "plan", "load_robot"} <= set(dir(smap_core))
    with pytest.raises(AttributeError, match="no attribute"):
        smap_core.no_such_name  # noqa: B018


def test_criterion_names_list_every_criterion():
    from smap_core.engine import certificates, criterion_names

    assert tuple(certificates.CRITERIA) == criterion_names.NAMES
    assert criterion_names.DEFAULT_CRITERION in certificates.CRITERIA


@pytest.mark.slow
def test_warm_fills_an_empty_cache(tmp_path):
    """About a minute of compilation: ``smap warm`` into an empty cache, then a search
    that finds every kernel there (the cache does not grow)."""
    env = {"NUMBA_CACHE_DIR": str(tmp_path)}
    out = _run("warm", "-q", env=env)
    assert out.returncode == 0, out.stderr
    files = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*.nbi"))
    assert files, "smap warm wrote nothing to the cache"
    out = _run("compute", "spatial6-small", "--splits", "2", "--epsilon", "0.1", "--workers", "1", "--no-checkpoint", "-q",
               "--out", str(tmp_path / "m.h5"), env=env)
    assert out.returncode == 0, out.stderr
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*.nbi")) == files, "the search compiled kernels smap warm had not"
