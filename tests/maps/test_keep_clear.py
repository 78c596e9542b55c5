"""keep_clear_step: near the map a projected step loses clearance only to second order; the push restores Delta."""

from __future__ import annotations

import numpy as np
import pytest

from smap_core.maps.keep_clear import keep_clear_step
from smap_core.maps.smap import load_map
from app.logic.maps import DATA_DIR


@pytest.fixture(scope="module")
def smap():
    return load_map(DATA_DIR / "spatial6.h5")


@pytest.fixture(scope="module")
def near_points(smap):
    """Points of the search box whose clearance is bounded by the map and lies in (0.02, 0.1) rad."""
    rng = np.random.default_rng(0)
    lo, hi = smap.search_lower, smap.search_upper
    pts = lo + (hi - lo) * rng.random((4000, smap.n))
    c = smap.certified_clearance(pts)
    ok = (np.asarray(c.bound) == "map") & (c.value > 0.02) & (c.value < 0.1)
    assert ok.sum() >= 5
    return pts[ok][:12]


def test_projected_step_keeps_the_clearance_to_second_order(smap, near_points) -> None:
    # where one box stays the nearest (the clearance is smooth); at a kink (another box or a face)
    # loss is first order in the gradients' gap, which the push of eq. 26-27 repairs (test below)
    rng = np.random.default_rng(1)
    checked = 0
    for q in near_points:
        c0, h = smap.clearance_and_gradient(q)
        h = h / np.linalg.norm(h)
        tangent = rng.normal(size=smap.n)
        tangent -= (tangent @ h) * h
        direction = -h + tangent / np.linalg.norm(tangent)  # into the map and along it
        direction /= np.linalg.norm(direction)
        for s in (1e-3, 4e-3, 1e-2):
            dq = s * direction
            out = keep_clear_step(smap, q, dq, beta_star=0.15)
            assert out.projected and abs(out.dq @ h) < 1e-12
            after = smap.certified_clearance(q + out.dq)
            if str(after.bound) != "map" or int(smap.nearest(q + out.dq)) != int(smap.nearest(q)):
                continue  # another bound (a box or a face of the search box) became the nearest: a kink
            checked += 1
            assert float(smap.clearance(q + out.dq)) >= float(c0) - 20.0 * s ** 2
            # unprojected, the same step loses clearance at first order (the check above can fail)
            assert float(smap.clearance(q + dq)) < float(c0) - 0.3 * s
    assert checked >= 10


def test_away_from_the_map_or_moving_away_nothing_changes(smap, near_points) -> None:
    q = near_points[0]
    c0, h = smap.clearance_and_gradient(q)
    dq = 0.01 * h / np.linalg.norm(h)  # moving away
    out = keep_clear_step(smap, q, dq, beta_star=0.15)
    assert not out.projected and np.array_equal(out.dq, dq)
    out = keep_clear_step(smap, q, -dq, beta_star=0.5 * float(c0))  # clearance above beta*: free to approach
    assert not out.projected and np.array_equal(out.dq, -dq)


def test_push_keeps_delta_along_a_long_slide(smap, near_points) -> None:
    # slide 200 steps of 0.01 rad into the map: with the push of eq. 26-27 the clearance stays >= Delta
    q = near_points[1].copy()
    delta = 0.01
    c0, h = smap.clearance_and_gradient(q)
    d = -h / np.linalg.norm(h) + 0.3 * np.random.default_rng(2).normal(size=smap.n)
    lo, hi = smap.search_lower + 0.02, smap.search_upper - 0.02
    for _ in range(200):
        out = keep_clear_step(smap, q, 0.01 * d / np.linalg.norm(d), beta_star=0.15, delta=delta)
        q = np.clip(q + out.dq, lo, hi)
        assert float(smap.clearance(q)) >= delta - 1e-9 or float(smap.certified_clearance(q).face_distance) < 0.03


def test_bad_input(smap) -> None:
    q = 0.5 * (smap.search_lower + smap.search_upper)
    with pytest.raises(ValueError, match=r"must have shape \(6,\)"):
        keep_clear_step(smap, q, np.zeros(5))
    with pytest.raises(ValueError, match=r"must be >= 0"):
        keep_clear_step(smap, q, np.zeros(6), beta_star=-1.0)
