"""Compiled (numba) SVD preconditioners of small float matrices, one matrix at a time.

The ``pa``/``pj``/``pr`` criteria precondition their Taylor models with the SVD of the
float matrix at each box's centre (``A0 = U S V^T``; ``P = S^-1 U^T``, ``Q = V[:, :m]``,
so that ``P A0 Q = I``). The matrices are small (3x3 to 12x12) and many; LAPACK's
``gesdd`` through ``numpy.linalg.svd`` spends most of its time on its own set-up there (a
6x6 matrix 11-14 us, a 12x12 one 33-43 us). :func:`svd_factors` runs the one-sided
(Hestenes) Jacobi SVD instead, in one compiled loop over the matrices: cyclic sweeps of
plane rotations of the columns of ``W = A0 V`` until every pair of columns is
orthogonal to working precision, then ``S_k = |W_k|``, ``U_k = W_k / S_k``, the columns
in decreasing ``S``.

Nothing certified rests on these factors: any float ``P``, ``Q`` keep the criteria's
proofs valid (they multiply Taylor models, whose arithmetic bounds its own rounding); the
SVD only makes the proofs tight. The factors agree with LAPACK's to rounding, up to the
sign of each singular pair (which leaves every pivot of ``P A Q`` the same bits: the
pivots of ``D X D`` for a diagonal ``D = +-1`` are those of ``X``, and every operation of
the elimination is symmetric in sign). A matrix's factors do not depend on the batch it is
in. ``tests/arith/test_svd_kernels.py`` checks them against ``numpy.linalg.svd``.
"""

from __future__ import annotations

import numba
from smap_core import _kernel_cache  # noqa: F401  (before any kernel: the kernel cache's place, the CPU)
import numpy as np

__all__ = ["svd_factors"]

_jit = numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")

TOL = 1e-15
"""A pair of columns ``w_p, w_q`` is rotated while ``|w_p . w_q| > TOL |w_p| |w_q|``."""
MAX_SWEEPS = 40
"""Sweeps before a matrix is given up as not converged (its factors then marked unusable;
a 12x12 matrix converges in about 8)."""


@_jit
def _factors(A, P, Q, good, W, V, norms, order):  # pragma: no cover - compiled
    # Jacobi on the columns of W = A^T (n x m): W V = U' S with orthonormal U' (n x m), so
    # A = V S U'^T: A's left factor is V (m x m) and its right one U' = W V / S.
    B, m, n = A.shape
    for b in range(B):
        finite = True
        for i in range(n):
            for j in range(m):
                x = A[b, j, i]
                if not np.isfinite(x):
                    finite = False
                W[i, j] = x
        for i in range(m):
            for j in range(m):
                V[i, j] = 1.0 if i == j else 0.0
        converged = False
        if finite:
            for _sweep in range(MAX_SWEEPS):
                rotated = False
                for p in range(m - 1):
                    for q in range(p + 1, m):
                        alpha = 0.0
                        beta = 0.0
                        gamma = 0.0
                        for i in range(n):
                            wp = W[i, p]
                            wq = W[i, q]
                            alpha += wp * wp
                            beta += wq * wq
                            gamma += wp * wq
                        if gamma == 0.0 or abs(gamma) <= TOL * np.sqrt(alpha) * np.sqrt(beta):
                            continue
                        rotated = True
                        zeta = (beta - alpha) / (2.0 * gamma)
                        t = 1.0 / (abs(zeta) + np.sqrt(1.0 + zeta * zeta))
                        if zeta < 0.0:
                            t = -t
                        c = 1.0 / np.sqrt(1.0 + t * t)
                        s = c * t
                        for i in range(n):
                            wp = W[i, p]
                            wq = W[i, q]
                            W[i, p] = c * wp - s * wq
                            W[i, q] = s * wp + c * wq
                        for i in range(m):
                            vp = V[i, p]
                            vq = V[i, q]
                            V[i, p] = c * vp - s * vq
                            V[i, q] = s * vp + c * vq
                if not rotated:
                    converged = True
                    break
        for j in range(m):
            acc = 0.0
            for i in range(n):
                acc += W[i, j] * W[i, j]
            norms[j] = np.sqrt(acc)
            order[j] = j
        # the singular pairs by decreasing value (insertion sort: m <= 12), ties in column order
        for j in range(1, m):
            k = order[j]
            i = j - 1
            while i >= 0 and norms[order[i]] < norms[k]:
                order[i + 1] = order[i]
                i -= 1
            order[i + 1] = k
        ok = converged
        for k in range(m):
            sk = norms[k]
            if not (sk > 0.0) or not np.isfinite(sk):
                ok = False
        good[b] = ok
        for k in range(m):
            col = order[k]
            sk = norms[col]
            for i in range(m):  # P = S^-1 (left factor)^T: row k is V_k^T / S_k
                P[b, k, i] = V[i, col] / sk if ok else 0.0
            for i in range(n):  # Q: column k is W_k / S_k
                Q[b, i, k] = W[i, col] / sk if ok else 0.0


def svd_factors(A0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``P = S^-1 U^T (B, m, m)``, ``Q = V[:, :m] (B, n, m)`` of ``A0 = U S V^T`` (float
    ``A0 (B, m, n)``, ``n >= m``) and ``good (B,)``: where they are usable (the matrix
    finite, the iteration converged, its ``m`` largest singular values positive; else
    ``P``, ``Q`` are zero there)."""
    A0 = np.ascontiguousarray(A0, dtype=np.float64)
    B, m, n = A0.shape
    P = np.empty((B, m, m))
    Q = np.empty((B, n, m))
    good = np.empty(B, dtype=np.bool_)
    _factors(A0, P, Q, good, np.empty((n, m)), np.empty((m, m)), np.empty(m), np.empty(m, dtype=np.int64))
    return P, Q, good
