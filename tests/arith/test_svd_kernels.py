"""The compiled Jacobi SVD preconditioners against numpy's LAPACK SVD."""

from __future__ import annotations

import numpy as np
import pytest

from smap_core.arith.svd_kernels import svd_factors
from smap_core.robot.robot import load_robot


def _matrices(shape, seed=0, count=300):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(count, *shape))
    # graded singular values (condition numbers up to 1e8), as near a singular sheet
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    S = S * np.logspace(0, -8, count)[:, None] ** (np.arange(S.shape[1]) / max(S.shape[1] - 1, 1))
    return (U * S[:, None, :]) @ Vt


@pytest.mark.parametrize("shape", [(3, 3), (6, 6), (6, 7), (12, 12)])
def test_factors_are_lapacks_up_to_sign(shape):
    A = _matrices(shape)
    m = shape[0]
    P, Q, good = svd_factors(A)
    assert good.all()
    U, S, Vt = np.linalg.svd(A)
    cond = S[:, 0] / S[:, -1]
    # the singular values: the rows of P = S^-1 U^T have norms 1 / S_k
    s = 1.0 / np.linalg.norm(P, axis=2)
    assert np.all(np.abs(s - S) <= 1e-13 * S[:, :1])  # LAPACK's own accuracy: eps |A|
    # Q spans the same singular directions (up to sign where the values are apart)
    V = np.swapaxes(Vt[:, :m, :], 1, 2)
    sign = np.sign(np.sum(Q * V, axis=1))
    gap = np.min(np.abs(np.diff(S, axis=1)) / S[:, :1], axis=1)
    apart = gap > 1e-6
    err = np.abs(Q * sign[:, None, :] - V).max(axis=(1, 2))
    assert np.all(err[apart] < 1e-14 * cond[apart] / gap[apart])
    # the preconditioned matrix at the centre is the identity, to rounding
    X = P @ A @ Q
    assert np.all(np.abs(X - np.eye(m)).max(axis=(1, 2)) < 1e-13 * cond)
    np.testing.assert_allclose(np.swapaxes(Q, 1, 2) @ Q, np.broadcast_to(np.eye(m), (len(A), m, m)), atol=1e-13)


def test_jacobians_of_the_robots():
    rng = np.random.default_rng(1)
    for name in ("planar3", "spatial6", "spatial7"):
        robot = load_robot(name)
        J = robot.generalized_jacobian(rng.uniform(-2.0, 2.0, (200, robot.model.n)))
        P, Q, good = svd_factors(J)
        assert good.all()
        S = np.linalg.svd(J, compute_uv=False)
        np.testing.assert_allclose(1.0 / np.linalg.norm(P, axis=2), S, rtol=1e-10)
        m = J.shape[1]
        assert np.abs(P @ J @ Q - np.eye(m)).max() < 1e-9


def test_unusable_matrices_are_marked():
    A = _matrices((6, 6), count=6)
    A[0, 2, 3] = np.nan
    A[1, 0, 0] = np.inf
    A[2] = 0.0
    A[3, 4] = 0.0  # rank 5: a zero row
    A[4, :, 1] = A[4, :, 0]  # rank 5: two equal columns
    P, Q, good = svd_factors(A)
    assert good.tolist() == [False, False, False, False, bool(good[4]), True]
    # where unusable, the factors are zero (a proof with them fails, never a wrong proof)
    assert not P[:4].any() and not Q[:4].any()
    if good[4]:  # two equal columns: rounding may leave a tiny last singular value
        assert 1.0 / np.linalg.norm(P[4], axis=1).min() < 1e-12 * np.linalg.norm(A[4], 2)


def test_a_matrix_gets_the_same_bits_in_any_batch():
    A = _matrices((6, 7), seed=3, count=64)
    P, Q, good = svd_factors(A)
    for i in (0, 17, 63):
        p, q, g = svd_factors(A[i : i + 1])
        assert g[0] == good[i]
        assert np.array_equal(p[0], P[i]) and np.array_equal(q[0], Q[i])
    p, q, _ = svd_factors(A[::-1])
    assert np.array_equal(p[::-1], P) and np.array_equal(q[::-1], Q)
