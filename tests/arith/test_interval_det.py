"""The compiled interval determinant sign against the vectorized reference, bit for bit."""

from __future__ import annotations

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
