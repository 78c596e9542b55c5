"""The on-demand certificates' API: results, the map as a cache, regions, budgets, bad input,
and the rounding of the distances (against mpmath)."""

from __future__ import annotations

import mpmath
import numpy as np
import pytest

import smap_core
from smap_core import ClearanceCertificate, PathCertificate, SmapError, certify_clearance, certify_path
from smap_core.certify.common import box_distance, down, up
from smap_core.resources import shipped


def data_path(name: str) -> str:
    return str(shipped("data") / name)

Q = np.array([0.3, -0.5, -1.5, 0.4, 1.2, 0.0])


@pytest.fixture(scope="module")
def robot():
    return smap_core.load_robot("spatial6")


def test_clearance_result(robot):
    c = certify_clearance(robot, Q)
    assert isinstance(c, ClearanceCertificate)
    assert c.inside and c.source == "boxes" and c.r_lo > 0.05
    assert c.r_hi is not None and c.r_hi > c.r_lo
    assert c.boxes > 0 and c.seconds > 0 and "certified clearance" in c.message


def test_budget_bounds_the_work(robot):
    from smap_core.certify.ball import BALL_FRACTIONS

    small = certify_clearance(robot, Q, budget=1, enough=None)
    big = certify_clearance(robot, Q, budget=300, enough=None)  # the whole budget: no stop short of it
    balls = len(BALL_FRACTIONS)  # tried first, beside the cover's budget
    assert small.boxes <= 1 + balls and 300 < big.boxes <= 300 + balls
    assert big.r_lo >= small.r_lo
    assert certify_clearance(robot, Q, budget=300).boxes <= big.boxes  # by default the proof may stop sooner
    none = certify_clearance(robot, Q, budget=0)
    assert none.boxes == 0 and none.r_lo == 0.0 and none.source == "none"


def test_outside_the_limits_nothing_is_certified(robot):
    q = Q.copy()
    q[2] = robot.upper[2] + 0.1
    c = certify_clearance(robot, q)
    assert not c.inside and c.r_lo == 0.0 and c.r_hi is None and c.boxes == 0
    assert "outside the region" in c.message and "panda_joint4" in c.message
    p = certify_path(robot, np.stack([Q, q]), margin=0.01)
    assert p.verdict == "undecided" and p.segment == 0 and "leaves the region" in p.message


def test_region_restricts_the_claim(robot):
    lo, hi = robot.lower.copy(), robot.upper.copy()
    lo[0], hi[0] = Q[0] - 0.01, Q[0] + 0.01
    c = certify_clearance(robot, Q, region=(lo, hi))
    assert c.inside and c.r_lo > 0
    q = Q.copy()
    q[0] += 0.02
    assert not certify_clearance(robot, q, region=(lo, hi)).inside


def test_map_is_a_cache(robot):
    smap = smap_core.load_map(data_path("spatial6-full.h5"))
    cl = smap.certified_clearance(Q)
    c0 = certify_clearance(robot, Q, smap=smap, budget=0)
    assert c0.r_lo == pytest.approx(float(cl.value)) and c0.source == ("map" if float(cl.value) > 0 else "none")
    c = certify_clearance(robot, Q, smap=smap)
    assert c.r_lo >= float(cl.value)
    other = smap_core.load_map(data_path("spatial7.h5"))
    with pytest.raises(SmapError, match="another robot"):
        certify_clearance(robot, Q, smap=other)
    with pytest.raises(SmapError, match="another robot"):
        certify_path(robot, np.stack([Q, Q]), margin=0.01, smap=other)


@pytest.mark.parametrize("q, match", [(Q[:5], "shape"), (np.r_[Q[:5], np.nan], "NaN"), (np.r_[Q[:5], np.inf], "NaN or inf"),
                                      (np.stack([Q, Q]), "one configuration"), ("abc", "numbers")])
def test_bad_q(robot, q, match):
    with pytest.raises(SmapError, match=match):
        certify_clearance(robot, q)


@pytest.mark.parametrize("margin", [0.0, -0.1, float("nan"), float("inf"), True, "0.1", None])
def test_bad_margin(robot, margin):
    with pytest.raises(SmapError, match="margin must be a positive number"):
        certify_path(robot, np.stack([Q, Q]), margin=margin)


@pytest.mark.parametrize("path, match", [(Q[None], "at least 2 waypoints"), (np.ones((3, 5)), "shape"),
                                         (np.stack([Q, np.r_[Q[:5], np.nan]]), "NaN")])
def test_bad_path(robot, path, match):
    with pytest.raises(SmapError, match=match):
        certify_path(robot, path, margin=0.01)


@pytest.mark.parametrize("budget", [-1, 1.5, True, "10"])
def test_bad_budget(robot, budget):
    with pytest.raises(SmapError, match="budget"):
        certify_clearance(robot, Q, budget=budget)


def test_bad_region(robot):
    with pytest.raises(SmapError, match="region"):
        certify_clearance(robot, Q, region=(robot.lower[:3], robot.upper))
    with pytest.raises(SmapError, match="inverted"):
        certify_clearance(robot, Q, region=(robot.upper, robot.lower))


def test_path_verdicts(robot):
    short = np.stack([Q, Q + np.r_[0.05, 0, 0, 0, 0, 0]])
    free = certify_path(robot, short, margin=0.02)
    assert isinstance(free, PathCertificate) and free.verdict == "free" and free.margin == 0.02 and free.t is None
    out = certify_path(robot, short, margin=0.02, budget=0)
    assert out.verdict == "undecided" and out.segment == 0 and out.t == 0.0 and "budget" in out.message


def test_path_on_the_sheet_is_never_free(robot):
    c = certify_clearance(robot, Q)
    a, b = c.witness
    v = certify_path(robot, np.stack([a, b]), margin=0.001)
    assert v.verdict == "crosses" and v.segment == 0
    v = certify_path(robot, np.stack([a, a + 1e-9 * (b - a)]), margin=0.05)  # not across, but within the margin
    assert v.verdict != "free"


def test_distance_rounding_against_mpmath():
    """``down`` and ``up`` of the float box distance enclose the exact distance (50 digits)."""
    rng = np.random.default_rng(0)
    mpmath.mp.dps = 50
    searched = np.array([True, True, True, False, True])
    for _ in range(300):
        q = rng.uniform(-3, 3, 5) * 10.0 ** rng.integers(-8, 1)
        lo = q + rng.uniform(-2, 2, 5) * 10.0 ** rng.integers(-9, 1, 5)
        hi = lo + rng.uniform(0, 1, 5) * 10.0 ** rng.integers(-9, 1, 5)
        d = float(box_distance(q, lo[None], hi[None], searched)[0])
        exact = mpmath.sqrt(sum(max(mpmath.mpf(lo[j]) - mpmath.mpf(q[j]), mpmath.mpf(q[j]) - mpmath.mpf(hi[j]), 0) ** 2
                                for j in range(5) if searched[j]))
        assert mpmath.mpf(float(down(d))) <= exact <= mpmath.mpf(float(up(d)))


def test_far_from_the_sheets_the_map_boxes_are_refined(robot):
    """With the whole-robot map, far from the singular sheets ``r_lo`` comes from the map's
    boxes refined (source "map and boxes") and reaches beyond both the map's own clearance
    and the cover without a map."""
    smap = smap_core.load_map(data_path("spatial6-full.h5"))
    q = np.array([-0.73, -1.44, -1.09, 2.5, 0.76, 0.0])  # far from the sheets, the map's boxes near it
    alone = certify_clearance(robot, q, enough=None)
    c = certify_clearance(robot, q, smap=smap, enough=None)
    assert c.source == "map and boxes" and 0 < c.boxes <= 96
    assert c.r_lo > max(alone.r_lo, float(smap.clearance(q))) + 0.02
    # the default stops at ENOUGH of the float distance to the nearest sign change: sooner, still beyond both
    quick = certify_clearance(robot, q, smap=smap)
    assert quick.boxes <= c.boxes and max(alone.r_lo, float(smap.clearance(q))) < quick.r_lo <= c.r_lo


@pytest.mark.parametrize("enough", [0, -0.5, float("nan"), float("inf"), "half", True])
def test_bad_enough(robot, enough):
    with pytest.raises(SmapError, match="enough must be"):
        certify_clearance(robot, Q, enough=enough)


def test_enough_stops_the_proof(robot):
    """``enough`` bounds the work: the proof stops at that fraction of the float distance to
    the nearest sign change (a smaller fraction, never more boxes), and None spends the budget."""
    qs = np.random.default_rng(5).uniform(robot.lower, robot.upper, (6, robot.n))
    for q in qs:
        full = certify_clearance(robot, q, enough=None)
        half = certify_clearance(robot, q, enough=0.3)
        assert half.boxes <= full.boxes and half.r_lo <= full.r_lo + 1e-12
    assert any(certify_clearance(robot, q, enough=0.3).boxes < certify_clearance(robot, q, enough=None).boxes for q in qs)


def test_map_radius_without_the_index_is_the_maps_clearance(robot):
    """``map_radius_at`` from the map's k-d tree (no distance index built) gives the map's
    certified clearance (``SMap.certified_clearance``, from the index) at every configuration."""
    from smap_core.certify.common import map_radius_at, setting

    fresh = smap_core.load_map(data_path("spatial6-full.h5"))
    st = setting(robot, None, fresh)
    qs = np.random.default_rng(9).uniform(robot.lower, robot.upper, (200, robot.n))
    tree = np.array([map_radius_at(st, q) for q in qs])
    assert not fresh.indexed  # the k-d tree answered
    value = fresh.certified_clearance(qs).value
    assert fresh.indexed and np.array_equal(tree, value) and np.count_nonzero(value) > 100
    assert np.array_equal([map_radius_at(st, q) for q in qs[:20]], value[:20])  # the index answers now
