"""Regularity of interval matrices: the paper's criterion 1 (Section III-A, eq. 14-15).

An interval matrix ``A = [Ac - D, Ac + D]`` is *regular* when every real matrix in it is
nonsingular.  Everything here is batched over leading axes: ``A`` has shape
``(*batch, n, n)`` (or ``(*batch, m, n)`` for ``full_rank``) and the answers have shape
``(*batch,)``.

Guarantees.  ``True`` is a proof (floating-point rounding included): the test returns
``True`` only if every member is nonsingular (has full rank).  ``False`` means "not
shown" (the sufficient condition failed), never "singular".  ``inverse_enclosure``
contains the inverse of every member; where regularity cannot be shown it is
``[-inf, inf]`` and ``VerifiedInverse.regular`` is False.

The common lemma (Rex & Rohn 1998, "Sufficient conditions for regularity and
singularity of interval matrices", SIAM J. Matrix Anal. Appl. 20, Thm. 3.1 / Cor. 3.2;
Neumaier 1990, "Interval methods for systems of equations", Sec. 4.1): for *any* real
matrix ``C``, if ``|I - C A'| <= G`` entrywise for every member ``A'`` and
``rho(G) < 1``, then ``rho(I - C A') <= rho(G) < 1`` (Perron-Frobenius monotonicity),
so ``C A' = I - (I - C A')`` is nonsingular and hence so is ``A'``.

* ``rex_rohn_regular`` mirrors eq. (15): ``rho(|Ac^-1| D) < 1``.  ``Ac^-1`` is only
  available approximately, as a float matrix ``C``; since ``C A' = C Ac + C (A' - Ac)``,
  ``|I - C A'| <= |I - C Ac| + |C| D =: G``, and ``G = |Ac^-1| D`` when ``C = Ac^-1``
  exactly, so the test is eq. (15) made rigorous.  ``G`` is bounded from above with
  directed rounding (``smap_core.arith.interval`` / ``smap_core.arith.rounding``).
* ``regular_preconditioned(A, C)`` uses ``G = mag(I - C A)`` with ``C A`` enclosed by an
  interval matrix product, for any preconditioner ``C``.
* ``spectral_radius_upper`` bounds ``rho(G)`` of a nonnegative ``G`` from above by the
  Collatz-Wielandt quotient ``max_i (G x)_i / x_i`` for a positive vector ``x``
  (Horn & Johnson, "Matrix Analysis", Thm. 8.1.26), with ``x`` from a few power
  iterations and the quotient evaluated with upward rounding.

Nothing here rounds by itself: rounding goes through ``smap_core.arith.rounding``.  The
error bounds of float matrix products assume classical (not Strassen-type)
multiplication in any summation order, with or without FMA, as numpy and OpenBLAS do.

Cost: a few microseconds per small matrix in batches of thousands: the approximate
inverse (Gauss-Jordan) and the Perron vector (8 squarings, then power steps) are compiled
loops per matrix (numba; neither needs rounding control: any positive vector and any
float ``C`` keep the tests rigorous), the bounded products are batched numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba
from smap_core import _kernel_cache  # noqa: F401  (before any kernel: the kernel cache's place, the CPU)
import numpy as np
from numpy.typing import NDArray

from smap_core.arith import rounding as rnd
from smap_core.errors import SmapError
from smap_core.arith.interval import Interval, matmul

__all__ = [
    "VerifiedInverse",
    "approximate_inverse",
    "full_rank",
    "inverse_enclosure",
    "nonneg_matmul_up",
    "regular_preconditioned",
    "rex_rohn_bound",
    "rex_rohn_regular",
    "spectral_radius_upper",
    "verified_inverse",
]

Array = NDArray[np.float64]

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


def _check_square(A: Interval, name: str) -> None:
    if not isinstance(A, Interval):
        raise SmapError(f"{name}: expected an Interval matrix, got {type(A).__name__}")
    if A.ndim < 2 or A.shape[-1] != A.shape[-2]:
        raise SmapError(f"{name}: expected shape (*batch, n, n), got {A.shape}")


def nonneg_matmul_up(X: Array, Y: Array) -> Array:
    """An upper bound of ``X @ Y`` for nonnegative float ``X (..., m, k)``, ``Y (..., k, n)``.

    ``fl(X @ Y) >= (1 - gamma_k) X Y - k 2^-1075`` in any summation order (Higham,
    eq. 3.13, plus underflow), so ``X Y <= (fl(X @ Y) + k 2^-1074)(1 + g)`` with
    ``g = rounding.matmul_gamma(k)``; each step rounded up.
    """
    k = X.shape[-1]
    g = rnd.matmul_gamma(k)
    with np.errstate(invalid="ignore", over="ignore"):
        p = np.matmul(X, Y)
        p = rnd.up(p + k * rnd.ETA)
        return rnd.up(p * (1.0 + 2.0 * g))


@_jit
def _perron_batch(G: Array, squarings: int, x_out: Array) -> None:
    """``_perron_vector`` on ``G (N, n, n)`` (finite, nonnegative), one matrix at a time."""
    N, n, _ = G.shape
    P = np.empty((n, n))
    Q = np.empty((n, n))
    x = np.empty(n)
    y = np.empty(n)
    for b in range(N):
        for i in range(n):
            for j in range(n):
                P[i, j] = G[b, i, j]
        for _ in range(squarings):
            s = 0.0
            for i in range(n):
                for j in range(n):
                    if P[i, j] > s or P[i, j] != P[i, j]:
                        s = P[i, j]
            if s > 0.0:
                for i in range(n):
                    for j in range(n):
                        P[i, j] /= s
            for i in range(n):
                for j in range(n):
                    acc = 0.0
                    for k in range(n):
                        acc += P[i, k] * P[k, j]
                    Q[i, j] = acc
            for i in range(n):
                for j in range(n):
                    P[i, j] = Q[i, j]
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += P[i, j]
            x[i] = acc
        for _ in range(4):
            s = 0.0
            for i in range(n):
                if x[i] > s or x[i] != x[i]:
                    s = x[i]
            for i in range(n):
                x[i] = (x[i] / s if s > 0.0 else 1.0) + 1e-12  # the delta J shift
            s = 0.0
            for i in range(n):
                if x[i] > s:
                    s = x[i]
            for i in range(n):
                acc = 0.0
                for j in range(n):
                    acc += G[b, i, j] * x[j]
                y[i] = acc + 1e-12 * s
            for i in range(n):
                x[i] = y[i]
        s = 0.0
        for i in range(n):
            if x[i] > s or x[i] != x[i]:
                s = x[i]
        for i in range(n):
            v = x[i] / s if s > 0.0 else 1.0
            if v != v or v == math.inf:
                v = 1.0
            elif v < 1e-12:
                v = 1e-12
            x_out[b, i] = v


def _perron_vector(G: Array, squarings: int) -> Array:
    """A positive approximate Perron vector of nonnegative finite ``G (*batch, n, n)``.

    ``P = G^(2^squarings)`` by repeated squaring (scaled to max entry 1 at each step),
    ``x = P 1``, then a few power steps on ``G + delta J``; only positivity (and
    finiteness) matters for the rigour of the Collatz-Wielandt bound, the rest is for
    tightness. Compiled: a loop per matrix (the batched numpy form spent most of its time
    in small reductions).
    """
    n = G.shape[-1]
    batch = G.shape[:-2]
    if n == 0:
        return np.ones((*batch, 0))
    flat = np.ascontiguousarray(G, dtype=np.float64).reshape(-1, n, n)
    x = np.empty((flat.shape[0], n))
    _perron_batch(flat, int(squarings), x)
    return x.reshape((*batch, n))


def _collatz_wielandt(G: Array, x: Array) -> Array:
    """``max_i (G x)_i / x_i`` rounded up, for nonnegative finite ``G`` and positive ``x``."""
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        y_up = nonneg_matmul_up(G, x[..., None])[..., 0]
        ratio = np.max(rnd.div_up(y_up, x), axis=-1, initial=0.0)
    return np.where(np.isnan(ratio), np.inf, ratio)


def spectral_radius_upper(G: Array, *, squarings: int = 8) -> Array:
    """A rigorous upper bound of the spectral radius of nonnegative ``G (*batch, n, n)``.

    Collatz-Wielandt: for any positive ``x``, ``rho(G) <= max_i (G x)_i / x_i``
    (Horn & Johnson, Thm. 8.1.26).  ``x`` approximates the Perron vector
    (``G^(2^squarings) 1`` by repeated squaring, then power steps with a tiny positive
    shift that keeps ``x > 0``); the bound is tight when ``x`` has converged and valid
    for any positive ``x``.  ``G x`` is bounded from above (``nonneg_matmul_up``) and
    the quotients are rounded up.  Non-finite entries give ``inf``.
    """
    G = np.asarray(G, dtype=np.float64)
    finite = np.isfinite(G).all(axis=(-2, -1))
    Gf = np.where(finite[..., None, None], G, 0.0)
    x = _perron_vector(Gf, squarings)
    return np.where(finite, _collatz_wielandt(Gf, x), np.inf)


@_jit
def _inverse_batch(M: Array, out: Array) -> None:
    """Gauss-Jordan with partial pivoting per matrix; NaN where singular or non-finite."""
    N, n, _ = M.shape
    A = np.empty((n, 2 * n))
    for b in range(N):
        ok = True
        for i in range(n):
            for j in range(n):
                v = M[b, i, j]
                if not (abs(v) < math.inf):
                    ok = False
                A[i, j] = v
                A[i, n + j] = 1.0 if i == j else 0.0
        for col in range(n):
            if not ok:
                break
            piv = col
            for r in range(col + 1, n):
                if abs(A[r, col]) > abs(A[piv, col]):
                    piv = r
            if not (A[piv, col] != 0.0):
                ok = False
                break
            if piv != col:
                for j in range(2 * n):
                    A[col, j], A[piv, j] = A[piv, j], A[col, j]
            d = A[col, col]
            for j in range(2 * n):
                A[col, j] /= d
            for r in range(n):
                if r != col:
                    f = A[r, col]
                    if f != 0.0:
                        for j in range(2 * n):
                            A[r, j] -= f * A[col, j]
        for i in range(n):
            for j in range(n):
                v = A[i, n + j] if ok else math.nan
                out[b, i, j] = v if abs(v) < math.inf else math.nan


def approximate_inverse(M: Array) -> Array:
    """Float inverses of ``M (*batch, n, n)``; singular or non-finite members give NaN.

    Only an approximation (the tests that use it are rigorous for any matrix): compiled
    Gauss-Jordan elimination with partial pivoting, a loop per matrix (for the small
    matrices here several times faster than batched LAPACK through ``numpy.linalg.inv``).
    """
    M = np.asarray(M, dtype=np.float64)
    n = M.shape[-1]
    batch = M.shape[:-2]
    flat = np.ascontiguousarray(M).reshape(-1, n, n)
    C = np.empty_like(flat)
    _inverse_batch(flat, C)
    return C.reshape((*batch, n, n))


def _preconditioner_ok(C: Array) -> tuple[Array, NDArray[np.bool_]]:
    ok = np.isfinite(C).all(axis=(-2, -1))
    return np.where(ok[..., None, None], C, 0.0), ok


def rex_rohn_bound(A: Interval) -> Array:
    """Upper bound of ``rho(|I - C Ac| + |C| D)`` with ``C ~ Ac^-1`` (eq. 15, rigorous).

    Shape ``(*batch,)``; ``inf`` where ``mid(A)`` could not be inverted.
    """
    _check_square(A, "rex_rohn_bound")
    n = A.shape[-1]
    Ac, D = A.midrad()
    C, ok = _preconditioner_ok(approximate_inverse(Ac))
    eye = np.eye(n)
    E = eye - matmul(C, Interval._make(Ac, Ac), method="midrad")  # encloses I - C Ac
    G = rnd.up(E.mag() + nonneg_matmul_up(np.abs(C), D))
    rho = spectral_radius_upper(G)
    return np.where(ok, rho, np.inf)


def rex_rohn_regular(A: Interval) -> NDArray[np.bool_]:
    """Sufficient regularity test of eq. (15) (Rex & Rohn 1998, Cor. 3.2), rigorous.

    Inclusion property: ``True`` at a batch index proves that every real matrix in
    ``A`` is nonsingular.  Shape ``(*batch, n, n)`` -> ``(*batch,)``.  See the module
    docstring for why the approximate ``C ~ mid(A)^-1`` keeps the proof valid.
    """
    return rex_rohn_bound(A) < 1.0


def regular_preconditioned(A: Interval, C: Any = None) -> NDArray[np.bool_]:
    """Regularity via ``rho(mag(I - C A)) < 1`` for any float preconditioner ``C``.

    ``C`` has shape ``(*batch, n, n)`` (broadcasting) or is None for ``mid(A)^-1``.
    ``C A`` is enclosed by the interval product (inf-sup), so ``mag(I - C A)`` bounds
    ``|I - C A'|`` for every member ``A'`` and the common lemma applies (Neumaier 1990,
    Sec. 4.1; Rex & Rohn 1998, Thm. 3.1).  ``True`` proves regularity.
    """
    _check_square(A, "regular_preconditioned")
    n = A.shape[-1]
    if C is None:
        C = approximate_inverse(A.mid())
    C = np.asarray(C, dtype=np.float64)
    if C.ndim < 2 or C.shape[-2:] != (n, n):
        raise SmapError(f"regular_preconditioned: expected C of shape (*batch, {n}, {n}), got {C.shape}")
    C, ok = _preconditioner_ok(C)
    G = (np.eye(n) - matmul(C, A)).mag()
    return ok & (spectral_radius_upper(G) < 1.0)


@dataclass(frozen=True)
class VerifiedInverse:
    """Result of ``verified_inverse``."""

    inverse: Interval
    """Encloses ``A'^-1`` for every member ``A'`` where ``regular``; ``[-inf, inf]``
    elsewhere.  Shape ``(*batch, n, n)``."""
    regular: NDArray[np.bool_]
    """True where regularity was proven, shape ``(*batch,)``."""
    rho: Array
    """Upper bound of ``rho(G)`` used in the proof, shape ``(*batch,)``."""


def verified_inverse(A: Interval, C: Any = None) -> VerifiedInverse:
    """A verified enclosure of the inverse of every member of ``A (*batch, n, n)``.

    Method (a Neumann-series bound, Neumaier 1990, Sec. 4.1, with the Collatz-Wielandt
    vector of ``spectral_radius_upper``; *not* the Hansen-Bliek-Rohn formula of Rohn &
    Farhadsefat [32], which needs exact ``mid(A)^-1``): with ``C ~ mid(A)^-1`` (or the
    given float ``C``) and ``G >= |I - C A'|`` (interval product), ``R' = I - C A'``
    gives ``A'^-1 = (I - R')^-1 C = C + sum_{k>=1} R'^k C``, so
    ``|A'^-1 - C| <= S := sum_{k>=1} G^k |C|``.  If ``G x <= lam x`` for positive ``x``
    and ``lam < 1``, then for ``Y = G |C|`` with column factors
    ``tau_j = max_l Y_lj / x_l``: ``S <= Y + x tau^T lam / (1 - lam)``.  Then
    ``A'^-1 in [C - S, C + S]``, all bounds rounded outward.
    """
    _check_square(A, "verified_inverse")
    n = A.shape[-1]
    batch = A.shape[:-2]
    if C is None:
        C = approximate_inverse(A.mid())
    C = np.broadcast_to(np.asarray(C, dtype=np.float64), (*batch, n, n))
    C, ok = _preconditioner_ok(C)
    G = (np.eye(n) - matmul(C, A)).mag()
    finite = ok & np.isfinite(G).all(axis=(-2, -1))
    G = np.where(finite[..., None, None], G, 0.0)
    # Collatz-Wielandt vector and bound (as in spectral_radius_upper, keeping x)
    x = _perron_vector(G, 8)
    lam = _collatz_wielandt(G, x)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        regular = finite & (lam < 1.0)
        lam_s = np.where(regular, lam, 0.5)
        factor = rnd.div_up(lam_s, rnd.sub_down(1.0, lam_s))  # >= lam / (1 - lam)
        absC = np.abs(C)
        Y = nonneg_matmul_up(G, absC)  # >= G |C|
        tau = np.max(rnd.div_up(Y, x[..., :, None]), axis=-2)  # (*batch, n): per column
        tail = rnd.mul_up(x[..., :, None], rnd.mul_up(tau, factor[..., None])[..., None, :])
        S = rnd.add_up(Y, tail)
        lo = rnd.sub_down(C, S)
        hi = rnd.add_up(C, S)
    mask = regular[..., None, None]
    lo = np.where(mask, lo, -np.inf)
    hi = np.where(mask, hi, np.inf)
    return VerifiedInverse(Interval._make(lo, hi), regular, np.where(finite, lam, np.inf))


def inverse_enclosure(A: Interval) -> Interval:
    """``verified_inverse(A).inverse``: encloses every member's inverse; ``[-inf, inf]``
    where regularity could not be shown (see ``verified_inverse`` for the flag)."""
    return verified_inverse(A).inverse


def full_rank(A: Interval) -> NDArray[np.bool_]:
    """Sufficient test that every member of an ``(*batch, m, n)`` interval matrix has full rank.

    The non-square extension of eq. (15) (Shary, ref. [36] of the paper: with the
    pseudo-inverse in place of the inverse).  Criterion used, rigorous for any float
    ``R``: for ``m <= n`` take ``R ~ mid(A)^+`` of shape ``(n, m)``; if the ``m x m``
    interval matrix ``A R`` is regular (``rho(mag(I - A R)) < 1``), then every
    ``A' R`` is nonsingular and ``rank A' >= rank A' R = m``.  For ``m > n`` the same
    with ``R A`` (``n x n``, ``R ~ mid(A)^+``), proving full column rank.  For
    ``m == n`` this is ``regular_preconditioned``.  ``True`` is a proof.
    """
    if not isinstance(A, Interval):
        raise SmapError(f"full_rank: expected an Interval matrix, got {type(A).__name__}")
    if A.ndim < 2:
        raise SmapError(f"full_rank: expected shape (*batch, m, n), got {A.shape}")
    m, n = A.shape[-2:]
    Am = A.mid()
    ok = np.isfinite(Am).all(axis=(-2, -1))
    Am = np.where(ok[..., None, None], Am, 0.0)
    with np.errstate(all="ignore"):
        R = np.linalg.pinv(Am)  # (*batch, n, m)
    R, okR = _preconditioner_ok(R)
    if m <= n:
        P = matmul(A, R)  # (*batch, m, m)
        k = m
    else:
        P = matmul(R, A)  # (*batch, n, n)
        k = n
    G = (np.eye(k) - P).mag()
    return ok & okR & (spectral_radius_upper(G) < 1.0)
