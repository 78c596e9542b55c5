"""The compiled kernels the package ships (``smap_core/_kernels``, ``smap_core._kernel_cache``):
current with the sources, covering every kernel module, and used by a new user's first run."""

from __future__ import annotations

import os
import pickle
import re
import subprocess
import sys
from pathlib import Path

import numba
import pytest

from smap_core import _kernel_cache as kc

PACKAGE = Path(kc.__file__).resolve().parent


def test_shipped_kernels_are_those_of_the_sources():
    """Fails after an edit of a kernel module until ``python scripts/build_kernel_cache.py`` runs."""
    shipped = kc.shipped_stamp()
    assert shipped.get("sources") == kc.source_digest(), \
        "smap_core/_kernels is older than the kernel sources: run python scripts/build_kernel_cache.py"
    same_numba = shipped["numba"] == numba.__version__
    assert (shipped["stamp"] == kc.stamp()) == same_numba
    indexes = sorted(kc.SHIPPED.rglob("*.nbi"))
    assert len(indexes) >= 30
    for path in indexes:
        with open(path, "rb") as f:
            version = pickle.load(f)
            stamp, overloads = pickle.loads(f.read())
        assert stamp == shipped["stamp"], path
        assert version == shipped["numba"], path
        assert overloads, path
        for key, data in overloads.items():
            assert key[1] == ("x86_64-unknown-linux-gnu", kc.PORTABLE_CPU, ""), (path, key[1])
            assert (path.parent / data).is_file(), (path, data)


def test_every_kernel_module_is_stamped_and_uses_the_cache():
    """A module that compiles kernels must be in ``KERNEL_MODULES`` (its edits start a new
    cache) and import ``_kernel_cache`` before it decorates them."""
    compiling = set()
    for path in PACKAGE.rglob("*.py"):
        text = path.read_text()
        if re.search(r"numba\.njit\(|@numba\.jit|numba\.jit\(", text) and path.name != "_kernel_cache.py":
            rel = path.relative_to(PACKAGE).as_posix()
            compiling.add(rel)
            first_jit = re.search(r"numba\.n?jit\(", text).start()
            hook = text.find("from smap_core import _kernel_cache")
            assert 0 <= hook < first_jit, f"{rel} decorates kernels before importing smap_core._kernel_cache"
    assert compiling, "no kernel module found"
    assert compiling <= set(kc.KERNEL_MODULES), compiling - set(kc.KERNEL_MODULES)
    # the inlined helpers' module too
    assert "arith/rounding.py" in kc.KERNEL_MODULES


def test_the_stamp_follows_every_kernel_source(tmp_path, monkeypatch):
    base = kc.stamp()
    kc.stamp.cache_clear()
    kc.source_digest.cache_clear()
    try:
        fake = tmp_path / "pkg"
        for rel in kc.KERNEL_MODULES:
            (fake / rel).parent.mkdir(parents=True, exist_ok=True)
            (fake / rel).write_bytes((PACKAGE / rel).read_bytes())
        monkeypatch.setattr(kc, "PACKAGE", fake)
        assert kc.stamp() == base
        kc.stamp.cache_clear()
        kc.source_digest.cache_clear()
        (fake / "arith/rounding.py").write_bytes((PACKAGE / "arith/rounding.py").read_bytes() + b"\n")
        assert kc.stamp() != base
    finally:
        kc.stamp.cache_clear()
        kc.source_digest.cache_clear()
        monkeypatch.undo()
    assert kc.stamp() == base


@pytest.mark.skipif(not kc.portable_cpu_possible(), reason="this host lacks the x86-64-v3 features the shipped kernels need")
@pytest.mark.skipif(kc.shipped_stamp().get("numba") != numba.__version__, reason="the shipped kernels are for another numba")
def test_a_new_user_runs_the_shipped_kernels(tmp_path):
    """A process with an empty user cache: the criterion's and the queries' kernels load
    from the shipped ones (copied into the user cache), none compiles."""
    code = """
import numpy as np
import smap_core
from smap_core.arith import interval_kernels as ik, tm_kernels as tk
from smap_core.engine import certificates as cert
from smap_core.maps import query
from smap_core.robot import float_kernels as fk
r = smap_core.load_robot("spatial6")
c = 0.5 * (r.lower + r.upper)
lo, hi = c - 0.01, c + 0.01
lo[-1] = hi[-1] = c[-1]
assert cert.pc(r.model, lo[None], hi[None], order=3)[0]
r.det_generalized_jacobian(c)
fns = [tk.run_tape, tk.precondition_eliminate]
hits = sum(sum(f.stats.cache_hits.values()) for f in fns)
misses = sum(sum(f.stats.cache_misses.values()) for f in fns)
print(hits, misses, tk.run_tape.stats.cache_path)
"""
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "SMAP_KERNEL_CACHE")}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    hits, misses, path = out.stdout.split()
    assert int(hits) >= 2 and int(misses) == 0, out.stdout
    assert Path(path).is_relative_to(tmp_path / "smap")
    assert (tmp_path / "smap" / f"kernels-{kc.stamp()[:16]}" / kc.STAMP_FILE).is_file()
