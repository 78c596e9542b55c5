"""refine_map and ``smap refine``: soundness against pinocchio, provenance, bad input."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from pin_reference import PinocchioRobot
from test_soundness import _singular_points

from smap_core.engine.refine import refine_map, refine_request
from smap_core.errors import SmapError
from smap_core.maps.merge import refinements
from smap_core.maps.smap import load_map

W, E = 0.03, 0.015


@pytest.fixture(scope="module")
def refined(small_spatial_map):
    smap = small_spatial_map
    around = smap.centre[len(smap) // 2].copy()
    return smap, around, refine_map(smap, around=around, half_width=W, epsilon=E, workers=1)


def _sub_box(smap, around):
    lo, hi = smap.search_lower.copy(), smap.search_upper.copy()
    s = smap.searched
    lo[s], hi[s] = np.maximum(around[s] - W, lo[s]), np.minimum(around[s] + W, hi[s])
    return lo, hi


def test_refined_map_encloses_pinocchio_singularities_of_the_sub_box(refined):
    smap, around, merged = refined
    lo, hi = _sub_box(smap, around)
    ref = PinocchioRobot("spatial6")
    rng = np.random.default_rng(1)
    points = []
    for _ in range(40):
        a, b = rng.uniform(lo, hi), rng.uniform(lo, hi)
        b[-1] = a[-1]  # the unsearched last joint: any value, held along the segment
        points += _singular_points(ref, a, b, samples=24)
    assert len(points) >= 5, "no singular configuration in the sub-box: the test proves nothing"
    q = np.array(points)
    inside = np.any(np.all((merged.lower[None] <= q[:, None]) & (q[:, None] <= merged.upper[None]), axis=-1), axis=1)
    assert inside.all(), f"{(~inside).sum()} of {len(q)} singular configurations lie outside the refined map"
    # and the refinement did refine: the sub-box holds smaller boxes than before
    in_sub = np.all((merged.lower >= lo - 1e-12) & (merged.upper <= hi + 1e-12), axis=1)
    widest = (merged.upper - merged.lower)[:, merged.searched].max(axis=1)
    assert in_sub.any() and widest[in_sub].max() <= E + 1e-12


def test_refined_map_keeps_both_provenances(refined, tmp_path):
    smap, around, merged = refined
    assert merged.epsilon == smap.epsilon and merged.created == smap.created
    assert merged.stats["seconds"] == smap.stats["seconds"]
    (rec,) = refinements(merged)
    lo, hi = _sub_box(smap, around)
    np.testing.assert_allclose(rec["lower"], lo)
    np.testing.assert_allclose(rec["upper"], hi)
    assert rec["epsilon"] == E and rec["seconds"] > 0 and rec["criterion"] == smap.criterion
    merged.save(tmp_path / "r.h5")
    back = load_map(tmp_path / "r.h5")
    assert refinements(back) == [rec]
    out = subprocess.run([sys.executable, "-m", "smap_core.cli", "info", str(tmp_path / "r.h5")],
                         capture_output=True, text=True, check=True).stdout
    assert "refined 1" in out and f"epsilon {E:g} rad" in out
    # unsearched joint stays unsearched, boxes keep its full range
    assert not back.searched[-1]
    assert np.all(back.lower[:, -1] == smap.search_lower[-1]) and np.all(back.upper[:, -1] == smap.search_upper[-1])


def test_refine_request_bad_input(small_spatial_map):
    smap = small_spatial_map
    q = smap.centre[0]
    with pytest.raises(SmapError, match="outside the map's search box"):
        refine_request(smap, q + 5.0, 0.1, 0.01)
    with pytest.raises(SmapError, match="half-width must be a positive"):
        refine_request(smap, q, 0.0, 0.01)
    with pytest.raises(SmapError, match="epsilon must be a positive"):
        refine_request(smap, q, 0.1, -1)
    with pytest.raises(SmapError, match="larger than the map's epsilon"):
        refine_request(smap, q, 0.1, 1.0)
    with pytest.raises(SmapError, match="needs 6 values"):
        refine_request(smap, q[:3], 0.1, 0.01)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "smap_core.cli", "refine", *args], capture_output=True, text=True, timeout=120)


def test_cli_refine_bad_input_is_one_line(small_spatial_map, tmp_path):
    path = tmp_path / "m.h5"
    small_spatial_map.save(path)
    q = ",".join(f"{v:.6f}" for v in small_spatial_map.centre[0])
    junk = tmp_path / "notes.txt"
    junk.write_text("precious")
    cases = [
        (["--around", "9,9,9,9,9,9", "--half-width", "0.1", "--epsilon", "0.01"], "outside"),
        (["--around", q, "--half-width", "0", "--epsilon", "0.01"], "half-width"),
        (["--around", q, "--half-width", "0.1", "--epsilon", "0"], "epsilon"),
        (["--around", q, "--half-width", "0.1", "--epsilon", "0.5"], "larger than"),
        (["--around", "1,2", "--half-width", "0.1", "--epsilon", "0.01"], "needs 6 values"),
    ]
    for extra, what in cases:
        r = _cli(str(path), *extra, "--out", str(tmp_path / "o.h5"))
        assert r.returncode == 2, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and what in r.stderr, r.stderr
    r = _cli(str(path), "--around", q, "--half-width", "0.01", "--epsilon", "0.01", "--out", str(junk))
    assert r.returncode == 2 and "not a map" in r.stderr and junk.read_text() == "precious"
    assert not (tmp_path / "o.h5").exists()
    r = _cli(str(tmp_path / "missing.h5"), "--around", q, "--half-width", "0.1", "--epsilon", "0.01", "--out", str(tmp_path / "o.h5"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


def test_cli_refine_writes_a_map(small_spatial_map, tmp_path):
    path = tmp_path / "m.h5"
    small_spatial_map.save(path)
    q = ",".join(f"{v:.6f}" for v in small_spatial_map.centre[len(small_spatial_map) // 3])
    r = _cli(str(path), "--around", q, "--half-width", "0.012", "--epsilon", "0.01", "--workers", "1", "-q",
             "--out", str(path))
    assert r.returncode == 0, r.stderr
    back = load_map(path)
    assert len(refinements(back)) == 1 and len(back) != len(small_spatial_map)
