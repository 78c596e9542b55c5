"""The on-demand certificates against an independent reference (pinocchio's J*, not smap_core's dynamics).

* no det J* sign change along many rays from ``q`` closer than ``r_lo`` (the last joint,
  on which the singularities do not depend, drawn at random along each ray);
* ``r_hi``'s two witness points have opposite pinocchio signs and lie within ``r_hi``;
* dense samples of a tube called free (points of the path plus offsets inside the margin)
  all have one pinocchio sign (the tube is connected and, if free, holds no zero of det J*);
* a "crosses" verdict's two points have opposite pinocchio signs;
* the redundant arm: sigma_min of pinocchio's J* stays positive inside ``r_lo``.
"""

from __future__ import annotations

import numpy as np
import pytest
from pin_reference import PinocchioRobot

import smap_core
from smap_core import certify_clearance, certify_path

S6 = np.array([True, True, True, True, True, False])


@pytest.fixture(scope="module")
def robot():
    return smap_core.load_robot("spatial6")


@pytest.fixture(scope="module")
def ref():
    return PinocchioRobot("spatial6")


def _configs(robot, count: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(robot.lower, robot.upper, (count, robot.n))


def _ray_points(robot, q, r, rays, samples, rng, searched):
    u = rng.normal(size=(rays, robot.n))
    u[:, ~searched] = 0.0
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    t = np.linspace(0.0, r, samples)
    pts = q + t[None, :, None] * u[:, None, :]
    pts[:, :, -1] = rng.uniform(robot.lower[-1], robot.upper[-1], (rays, 1))  # any value of the last joint
    inside = np.all((pts >= robot.lower) & (pts <= robot.upper), axis=2)
    return pts, inside


def test_no_sign_change_within_r_lo(robot, ref):
    rng = np.random.default_rng(11)
    certified = 0
    for q in _configs(robot, 8, seed=3):
        c = certify_clearance(robot, q)
        assert c.inside and c.r_lo >= 0.0
        if c.r_lo == 0.0:
            continue
        certified += 1
        pts, inside = _ray_points(robot, q, c.r_lo, rays=48, samples=12, rng=rng, searched=S6)
        s0 = np.sign(ref.det_generalized_jacobian(q))
        signs = np.array([[np.sign(ref.det_generalized_jacobian(p)) if ok else s0 for p, ok in zip(row, ins)]
                          for row, ins in zip(pts, inside)])
        assert np.all(signs == s0), f"a det J* sign change within r_lo = {c.r_lo} of {q}"
    assert certified >= 5, "too few configurations certified for the test to mean anything"


def test_r_hi_witnesses_have_opposite_pinocchio_signs(robot, ref):
    found = 0
    for q in _configs(robot, 8, seed=4):
        c = certify_clearance(robot, q)
        if c.r_hi is None:
            continue
        found += 1
        a, b = c.witness
        assert np.sign(ref.det_generalized_jacobian(a)) * np.sign(ref.det_generalized_jacobian(b)) < 0
        for p in (a, b):
            assert np.linalg.norm((p - q)[S6]) <= c.r_hi
            assert np.all((p >= robot.lower) & (p <= robot.upper))
        assert c.r_hi >= c.r_lo  # a proven singular configuration cannot lie inside the proven ball
    assert found >= 5


def _tube_samples(path, margin, per_segment, rng, searched):
    t = rng.uniform(0.0, 1.0, (len(path) - 1, per_segment, 1))
    pts = path[:-1, None] + t * (path[1:] - path[:-1])[:, None]
    off = rng.normal(size=pts.shape)
    off[..., ~searched] = 0.0
    off *= (margin * rng.uniform(0, 1, pts.shape[:2] + (1,)) ** 0.2) / np.linalg.norm(off, axis=-1, keepdims=True)
    return (pts + off).reshape(-1, path.shape[1])


def test_free_tubes_have_one_pinocchio_sign(robot, ref):
    rng = np.random.default_rng(5)
    free = 0
    for q in _configs(robot, 6, seed=6):
        d = rng.normal(size=robot.n)
        d[~S6] = 0.0
        path = q + np.linspace(0.0, 0.15, 8)[:, None] * d / np.linalg.norm(d)
        path = np.clip(path, robot.lower, robot.upper)
        c = certify_path(robot, path, margin=0.01)
        assert c.verdict in ("free", "crosses", "undecided")
        if c.verdict != "free":
            continue
        free += 1
        assert c.margin == 0.01 and c.segment is None
        pts = _tube_samples(path, 0.01, 40, rng, S6)
        pts = pts[np.all((pts >= robot.lower) & (pts <= robot.upper), axis=1)]
        signs = {np.sign(ref.det_generalized_jacobian(p)) for p in pts}
        assert len(signs) == 1, f"a tube called free holds both signs of det J* (path from {path[0]})"
    assert free >= 3


def test_crosses_verdicts_have_opposite_pinocchio_signs(robot, ref):
    crossed = 0
    for q in _configs(robot, 8, seed=7):
        c = certify_clearance(robot, q)
        if c.r_hi is None:
            continue
        b = c.witness[1]
        end = np.clip(q + 1.05 * (b - q), robot.lower, robot.upper)
        path = np.stack([q, 0.5 * (q + end), end])
        v = certify_path(robot, path, margin=0.01)
        if v.verdict != "crosses":
            continue
        crossed += 1
        wa, wb = v.witness
        assert np.sign(ref.det_generalized_jacobian(wa)) * np.sign(ref.det_generalized_jacobian(wb)) < 0
        assert v.segment in (0, 1) and 0.0 <= v.t <= 1.0
        # the witnesses lie on the reported segment
        a0, a1 = path[v.segment], path[v.segment + 1]
        for w in (wa, wb):
            s = np.dot(w - a0, a1 - a0) / np.dot(a1 - a0, a1 - a0)
            assert np.linalg.norm(a0 + s * (a1 - a0) - w) < 1e-9
    assert crossed >= 3


def test_redundant_arm_r_lo_keeps_full_rank():
    robot = smap_core.load_robot("spatial7")
    ref = PinocchioRobot("spatial7")
    rng = np.random.default_rng(8)
    searched = np.ones(robot.n, dtype=bool)
    searched[-1] = False
    certified = 0
    for q in _configs(robot, 3, seed=9):
        c = certify_clearance(robot, q)
        assert c.r_hi is None and c.witness is None
        if c.r_lo == 0.0:
            continue
        certified += 1
        pts, inside = _ray_points(robot, q, c.r_lo, rays=24, samples=8, rng=rng, searched=searched)
        sig = [np.linalg.svd(ref.generalized_jacobian(p), compute_uv=False)[-1] for p in pts[inside]]
        assert min(sig) > 0.0
    assert certified >= 2


def _near_sheet(robot, count: int, seed: int) -> np.ndarray:
    """Configurations 0.02 to 0.1 rad (along a random ray) before a float det J* sign change."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        q = rng.uniform(robot.lower, robot.upper)
        u = rng.normal(size=robot.n)
        u[~S6] = 0.0
        u /= np.linalg.norm(u)
        t = np.linspace(0.0, 1.5, 301)
        pts = np.clip(q + t[:, None] * u, robot.lower, robot.upper)
        s = np.sign(robot.det_generalized_jacobian(pts))
        k = np.flatnonzero(s != s[0])
        if k.size and t[k[0]] > 0.1:
            out.append(pts[np.searchsorted(t, t[k[0]] - rng.uniform(0.02, 0.1))])
    return np.array(out)


def test_proven_balls_hold_no_pinocchio_sign_change(robot, ref):
    """The balls ``ball_radius`` proves around configurations near a singular sheet hold one
    pinocchio det J* sign on rays to their sphere, along the direction down the gradient of
    |det J*| (straight at the sheet) and random ones, beyond the joint limits too (the ball is
    proven whole)."""
    from smap_core.certify.ball import BALL_CAPS, BALL_FRACTIONS, ball_radius, singular_witness
    from smap_core.certify.common import setting

    st = setting(robot, None, None)
    rng = np.random.default_rng(12)
    proven = 0
    for q in _near_sheet(robot, 6, seed=5):
        _, _, r_float = singular_witness(st, q)
        radii = np.unique(np.minimum(BALL_FRACTIONS * r_float, BALL_CAPS))
        rho, tried = ball_radius(st, q, radii)
        assert tried == len(radii)
        if rho == 0.0:
            continue
        proven += 1
        d0 = ref.det_generalized_jacobian(q)
        g = np.array([(ref.det_generalized_jacobian(q + 1e-6 * e) - d0) / 1e-6 for e in np.eye(robot.n)])
        u = np.vstack([-np.sign(d0) * g, rng.normal(size=(40, robot.n))])
        u[:, ~S6] = 0.0
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        t = np.r_[np.linspace(0.0, rho, 9), rho]
        pts = q + t[None, :, None] * u[:, None, :]
        pts[:, :, -1] = rng.uniform(robot.lower[-1], robot.upper[-1], (len(u), 1))
        signs = np.array([[np.sign(ref.det_generalized_jacobian(p)) for p in row] for row in pts])
        assert np.all(signs == np.sign(d0)), f"a det J* sign change within the proven ball {rho} of {q}"
    assert proven >= 4, proven


def test_ball_bound_proves_larger_cubes_than_the_box_bound(robot):
    """``ball_free`` (pivots bounded over the ball inscribed in the cube) proves every cube
    around ``q`` that ``pj3`` (over the whole cube) proves, and larger ones: the largest
    radius each proves, by bisection, near the singular sheets."""
    from smap_core.engine.certificates import ball_free, pj

    def largest(test, q):
        a, b = 0.0, 0.5
        for _ in range(12):
            m = 0.5 * (a + b)
            ok = test(robot.model, np.where(S6, q - m, q)[None], np.where(S6, q + m, q)[None])[0]
            a, b = (m, b) if ok else (a, m)
        return a

    larger = 0
    for q in _near_sheet(robot, 6, seed=5):
        box, ball = largest(lambda m, lo, hi: pj(m, lo, hi, order=3), q), largest(ball_free, q)
        assert ball >= box > 0.0
        larger += ball > 1.04 * box
    assert larger >= 3


def test_inscribed_radius_ball_lies_in_the_ellipsoid():
    """``inscribed_radius``: points at that distance from ``q`` (along axes and along exact
    rational unit vectors) satisfy ``sum ((t - c) / h)^2 <= 1`` in exact rational arithmetic."""
    from fractions import Fraction

    from smap_core.certify.common import inscribed_radius

    rng = np.random.default_rng(2)
    for _ in range(200):
        q = rng.uniform(-3, 3, size=6)
        r = 10.0 ** rng.uniform(-8, 0)
        lo, hi = np.where(S6, q - r, q), np.where(S6, q + r, q)
        rho = float(inscribed_radius(q, lo[None], hi[None], S6)[0])
        assert 0.0 < rho <= r
        c = [(Fraction(a) + Fraction(b)) / 2 for a, b in zip(lo, hi)]
        h = [(Fraction(b) - Fraction(a)) / 2 for a, b in zip(lo, hi)]
        dirs = [{j: Fraction(s)} for j in range(5) for s in (1, -1)] + [{0: Fraction(3, 5), 1: Fraction(-4, 5)},
                                                                         {2: Fraction(-5, 13), 4: Fraction(12, 13)}]
        for dvec in dirs:
            t = {j: Fraction(q[j]) + Fraction(rho) * v for j, v in dvec.items()}
            total = sum(((t.get(j, Fraction(q[j])) - c[j]) / h[j]) ** 2 for j in range(5))
            assert total <= 1, (q, r, rho)


def test_map_cover_holds_no_pinocchio_sign_change(robot, ref):
    """The whole-robot map's boxes refined around ``q`` (``ball.map_search``), let run to the
    cube's half-width with a large budget (not stopped short of the sheet as
    ``certify_clearance`` stops it): no pinocchio det J* sign change along rays from ``q``
    within its radius, straight down the gradient of |det J*| and towards ``r_hi``'s
    witness too, and never a radius beyond a proven singular configuration."""
    from smap_core.certify.ball import R_CAP, map_search, singular_witness
    from smap_core.certify.common import setting
    from smap_core.resources import shipped

    smap = smap_core.load_map(str(shipped("data") / "spatial6-full.h5"))
    st = setting(robot, None, smap)
    rng = np.random.default_rng(21)
    checked = 0
    for q in _configs(robot, 12, seed=8):
        r_hi, witness, r_float = singular_witness(st, q)
        if r_float < 0.3:
            continue
        r, tried = map_search(st, q, 300, reach=R_CAP)
        assert tried <= 300
        if r == 0.0:
            continue
        checked += 1
        if r_hi is not None:
            assert r < r_hi, f"the map cover's radius {r} reaches the proven singular configuration at {r_hi}"
        d0 = ref.det_generalized_jacobian(q)
        g = np.array([(ref.det_generalized_jacobian(q + 1e-6 * e) - d0) / 1e-6 for e in np.eye(robot.n)])
        u = np.vstack([-np.sign(d0) * g, rng.normal(size=(30, robot.n))] + ([witness[0] - q] if witness else []))
        u[:, ~S6] = 0.0
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        t = np.linspace(0.0, r, 14)
        pts = q + t[None, :, None] * u[:, None, :]
        pts[:, :, -1] = rng.uniform(robot.lower[-1], robot.upper[-1], (len(u), 1))
        inside = np.all((pts >= robot.lower) & (pts <= robot.upper), axis=2)
        signs = np.array([[np.sign(ref.det_generalized_jacobian(p)) if ok else np.sign(d0) for p, ok in zip(row, ins)]
                          for row, ins in zip(pts, inside)])
        assert np.all(signs == np.sign(d0)), f"a det J* sign change within the map cover's radius {r} of {q}"
    assert checked >= 4, checked


def test_map_cover_claims_nothing_beyond_a_read_region(robot):
    """A map read for a region holds no box outside it: the map cover (and the map's own
    clearance) stop at that region's faces inside the joint limits."""
    from smap_core.certify.ball import map_search
    from smap_core.certify.common import setting
    from smap_core.maps.smap import SMap
    from smap_core.resources import shipped

    q = np.array([1.5, 0.9, -1.0, -1.2, 2.0, 0.0])  # far from the sheets (about 0.6 rad)
    lo, hi = q - 0.15, q + 0.15
    lo[-1], hi[-1] = robot.lower[-1], robot.upper[-1]
    part = SMap.read_region(str(shipped("data") / "spatial6-full.h5"), lo, hi)
    whole = smap_core.load_map(str(shipped("data") / "spatial6-full.h5"))
    r_part, _ = map_search(setting(robot, None, part), q, 200)
    r_whole, _ = map_search(setting(robot, None, whole), q, 200)
    assert r_part <= 0.15 < r_whole
    assert float(part.clearance(q)) <= 0.15 < float(whole.clearance(q)) + 0.15
    assert not bool(part.segment_check(q, q + np.r_[0.3, 0, 0, 0, 0, 0]).free)
