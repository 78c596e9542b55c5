"""The compiled interval determinant sign against the vectorized reference, bit for bit."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from smap_core.arith import interval_det
from smap_core.arith.interval import Interval
from smap_core.engine import probes
from smap_core.robot import dynamics
from smap_core.robot.robot import load_robot


def _random_matrices(rng: np.random.Generator, K: int, d: int, width: float) -> Interval:
    mid = rng.normal(size=(K, d, d)) * 10.0 ** rng.uniform(-3, 3, size=(K, 1, 1))
    rad = np.abs(rng.normal(size=(K, d, d))) * width * np.abs(mid)
    mid[rng.random(size=(K, d, d)) < 0.05] = 0.0  # exact zeros: pivoting ties
    return Interval(mid - rad, mid + rad)


@pytest.mark.parametrize("d", [1, 3, 6, 12])
@pytest.mark.parametrize("width", [0.0, 1e-12, 1e-3, 0.3])
def test_det_sign_matches_reference(d: int, width: float) -> None:
    rng = np.random.default_rng(d * 1000 + int(width * 1e6))
    A = _random_matrices(rng, 400, d, width)
    ref = probes.det_sign(A)
    got = interval_det.det_sign(A)
    assert got.dtype == np.int8 and np.array_equal(got, ref)
    if width < 1e-3:
        assert np.count_nonzero(got) > 300  # decided nearly everywhere: the test compares signs
        sign = np.sign(np.linalg.det(0.5 * (A.lo + A.hi)))
        assert np.array_equal(got[got != 0], sign[got != 0])
    if width >= 0.3 and d >= 6:
        assert np.count_nonzero(got == 0) > 0  # and undecided cases


@pytest.mark.parametrize("robot", ["planar3", "spatial6"])
def test_point_det_sign_on_robot_matrices(robot: str) -> None:
    """On the robot's A at points (what ``proven_singular`` proves): the reference's signs,
    and the float determinant's sign where decided."""
    r = load_robot(robot)
    rng = np.random.default_rng(3)
    q = rng.uniform(-1.5, 1.5, size=(300, r.n))
    A = dynamics.a_matrix(r.model, Interval.point(q))
    ref = probes.det_sign(A)
    assert np.array_equal(interval_det.det_sign(A), ref)
    assert np.array_equal(probes.point_det_sign(r.model, q), ref)
    decided = ref != 0
    assert decided.sum() > 250
    assert np.array_equal(ref[decided], np.sign(r.det_generalized_jacobian(q[decided])).astype(np.int8))


def test_det_sign_rejects_non_square() -> None:
    with pytest.raises(ValueError, match=r"\(K, d, d\)"):
        interval_det.det_sign(Interval(np.zeros((2, 3, 4)), np.zeros((2, 3, 4))))


def _exact_det(M: np.ndarray) -> Fraction:
    """det of a float matrix in exact rational arithmetic (fraction-free of rounding)."""
    a = [[Fraction(float(v)) for v in row] for row in M]
    n, det = len(a), Fraction(1)
    for k in range(n):
        p = next((i for i in range(k, n) if a[i][k] != 0), None)
        if p is None:
            return Fraction(0)
        if p != k:
            a[k], a[p] = a[p], a[k]
            det = -det
        det *= a[k][k]
        for i in range(k + 1, n):
            f = a[i][k] / a[k][k]
            if f:
                a[i] = [x - f * y for x, y in zip(a[i], a[k])]
    return det


@pytest.mark.parametrize("zeros", [0.3, 0.6])
def test_det_sign_with_structural_zeros(zeros: float) -> None:
    """Exact-zero entries (as in the robot's block matrices) leave updates exact: the
    compiled kernel equals the reference, and each decided sign is the exact one."""
    rng = np.random.default_rng(int(zeros * 10))
    M = rng.standard_normal((200, 8, 8))
    M[rng.random(M.shape) < zeros] = 0.0
    M[:, np.arange(8), np.arange(8)] += 3.0  # mostly regular
    A = Interval.point(M)
    ref = probes.det_sign(A)
    assert np.array_equal(interval_det.det_sign(A), ref)
    decided = np.flatnonzero(ref)
    assert len(decided) > 150
    for b in decided[:80]:
        exact = _exact_det(M[b])
        assert exact != 0 and ref[b] == (1 if exact > 0 else -1)
    # the same matrices widened: containment still decides the exact sign of the centre
    W = Interval(M - 1e-9, M + 1e-9)
    wref = probes.det_sign(W)
    assert np.array_equal(interval_det.det_sign(W), wref)
    for b in np.flatnonzero(wref)[:40]:
        assert wref[b] == (1 if _exact_det(M[b]) > 0 else -1)


@pytest.mark.parametrize("d", [1, 3, 6, 12])
@pytest.mark.parametrize("width", [0.0, 1e-12, 1e-3, 0.3])
@pytest.mark.parametrize("K", [1, 5, 5 * interval_det.LANES + 3])
def test_lanes_give_the_signs_of_one_matrix_at_a_time(d: int, width: float, K: int) -> None:
    """``det_sign``'s lanes (``LANES`` matrices side by side, a partial last pass, fewer
    lanes for a smaller batch) give each matrix the sign of the vectorized reference on
    it: pivoting ties, exact zeros, NaN entries, undecided matrices."""
    rng = np.random.default_rng(d * 7 + int(width * 1e6) + K)
    A = _random_matrices(rng, K, d, width)
    lo, hi = np.array(A.lo), np.array(A.hi)
    lo[min(7, K - 1), 0, 0] = hi[min(7, K - 1), 0, 0] = np.nan
    if d > 1 and K > 11:
        lo[11, 1, :] = hi[11, 1, :] = 0.0
    A = Interval._make(lo, hi)  # unchecked: the NaN entries stay
    ref = probes.det_sign(A)
    got = interval_det.det_sign(A)
    assert np.array_equal(got, ref)
    if width < 1e-3 and K > 1:
        assert np.count_nonzero(got) > K // 2  # mostly decided: the test compares signs
