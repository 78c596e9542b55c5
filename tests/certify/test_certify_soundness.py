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
