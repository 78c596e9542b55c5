"""Monomial spaces and the rigorous kernels under ``smap_core.arith.taylor``.

A :class:`TMSpace` ``(nvars, order)`` lists the monomials ``x^e = x_0^e_0 ... x_{n-1}^e_{n-1}``
with ``|e| <= order`` in graded order (degree 0, then the ``n`` variables, then degree 2
in lexicographic order, ...), so that the space of a lower order is a *prefix* of a
higher one.  It holds the precomputed tables every Taylor-model operation needs: the
exponent table, the degree blocks, the multiplication pairs ``(i, j)`` with
``deg_i + deg_j <= order`` sorted by target monomial (a sparse 0/1 matrix sums the
products into their targets), the pure powers ``x_j^i`` and the even/odd split used by
the range bound.  Spaces are cached: ``TMSpace(5, 3) is TMSpace(5, 3)``.

The fused kernels at the end (numba, one pass over ``(P, N)`` coefficient rows) compute
order <= 2 products, sums and degree sums of absolute values; their float operations are
the same rounded operations as numpy's, so the same a-priori bounds hold.

The helpers below (and :func:`range_bound`, the body of ``TaylorModel.bound``) return
*upper bounds of exact real quantities* from float data,
computed in round-to-nearest and then moved up with :func:`smap_core.arith.rounding.up`
(the one module that rounds bounds): the proofs are the error bounds of
Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd ed., eqs. 3.8, 3.13 and
4.4, as folded into ``rounding.gamma``, ``rounding.sum_gamma`` and
``rounding.matmul_gamma``.
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smap_core.errors import SmapError
from smap_core.arith.rounding import (
    ETA,
    add_down,
    add_up,
    div_up,
    down_raw,
    gamma,
    matmul_gamma,
    next_up,
    sub_down,
    sum_gamma,
    up,
    up_raw,
)

Array = NDArray[np.float64]

try:  # numba fuses the order <= 2 kernels into one pass; without it numpy runs them
    import numba

    from smap_core import _kernel_cache  # noqa: F401  (before any kernel: the kernel cache's place, the CPU)

    _njit = numba.njit(cache=True, fastmath=False, nogil=True)
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only without numba
    HAVE_NUMBA = False

    def _njit(f: Any) -> Any:
        return f

BOUND_FLOOR = 2.0**-300
"""Floor of the upper bounds of nonnegative error terms (degree sums, remainder radii).

Raising an upper bound keeps it an upper bound.  An exactly zero error term would
otherwise be bounded by a subnormal (``up(0) = 2^-1074``), and float arithmetic on
subnormal operands is about ten times slower on x86; ``2^-300 ~ 5e-91`` keeps every
later product of a few such bounds (times ``gamma``) in the normal range and is far
below any remainder that matters."""

_CHUNK_ELEMENTS = 1 << 15
"""Products per chunk of the multiplication kernel (keeps the temporaries in cache)."""
_MATMUL_CHUNK = 1 << 17
"""Gathered operand entries per chunk of the matrix-product kernel."""


def _fac(g: float) -> float:
    """A float >= 1 + g (exact reals)."""
    return float(up(1.0 + g))


@lru_cache(maxsize=None)
def sum_factor(n: int) -> float:
    """``F`` with ``sum(x) <= F * fl(sum(x))`` for ``n`` nonnegative terms, any order."""
    return _fac(sum_gamma(n))


@lru_cache(maxsize=None)
def matmul_factor(k: int) -> float:
    """``F`` with ``(A @ B)_ij <= F * (fl(A @ B)_ij + k ETA)`` for nonnegative A, B."""
    return _fac(matmul_gamma(k))


def ub_sum(x: Array, axis: int = 0) -> Array:
    """Upper bound of the exact sum over ``axis`` of the nonnegative array ``x``."""
    n = x.shape[axis]
    if n == 0:
        return np.zeros(x.shape[:axis] + x.shape[axis + 1 :])
    return up(np.sum(x, axis=axis) * sum_factor(n))


def ub_mul(x: Any, y: Any) -> Array:
    """Upper bound of ``x * y`` for nonnegative ``x``, ``y`` (``0 * inf`` gives ``inf``)."""
    return up(np.multiply(x, y))


def ub_add(x: Any, y: Any) -> Array:
    """Upper bound of ``x + y`` (exact reals)."""
    return up(np.add(x, y))


def ub_matmul(x: Array, y: Array) -> Array:
    """Upper bound of ``x @ y`` for nonnegative ``x``, ``y`` (batched, any BLAS order)."""
    k = x.shape[-1]
    x, y = np.maximum(x, BOUND_FLOOR), np.maximum(y, BOUND_FLOOR)  # larger: still bounds; no subnormals
    return up(up(_matmul(x, y) + k * ETA) * matmul_factor(k))


def _matmul(x: Array, y: Array) -> Array:
    """``np.matmul(x, y)``; a batch ``x`` times one matrix ``y`` as a single 2-D product (the
    same sums of ``k`` products per entry, in some order: the same error bounds)."""
    if y.ndim == 2 and x.ndim > 2:
        return np.matmul(x.reshape(-1, x.shape[-1]), y).reshape(x.shape[:-1] + (y.shape[-1],))
    return np.matmul(x, y)


def ub_mag(lo: Array, hi: Array) -> Array:
    """``max(|lo|, |hi|)``: the magnitude of the interval ``[lo, hi]`` (exact)."""
    return np.maximum(np.abs(lo), np.abs(hi))


class TMSpace:
    """The monomials of a Taylor model in ``nvars`` variables up to total degree ``order``.

    Construct with ``TMSpace(nvars, order)`` (``nvars >= 0``, ``order >= 1``; ``nvars = 0``
    holds constants with remainders only); equal arguments return the same cached
    object.  Attributes (all read-only numpy arrays):

    - ``size``: ``P = C(nvars + order, order)``, the number of monomials;
    - ``exponents``: shape ``(P, nvars)``, graded order, ``exponents[0] = 0`` and
      ``exponents[1 + j] = e_j`` (the variable ``x_j``);
    - ``degree``: shape ``(P,)``; ``degree_starts``: shape ``(order + 1,)``, the first
      index of each degree block;
    - ``power_index``: shape ``(nvars, order + 1)``, the index of ``x_j^i``;
    - ``mul_i``, ``mul_j``: shape ``(K,)``, the pairs with ``deg_i + deg_j <= order``,
      sorted by target; ``mul_sum``: a sparse ``(P, K)`` 0/1 matrix that sums the pair
      products into the target monomials; ``mul_terms``: the largest number of pairs
      for one target.
    """

    __slots__ = (
        "nvars",
        "order",
        "size",
        "exponents",
        "degree",
        "degree_starts",
        "degree_block_max",
        "power_index",
        "mul_i",
        "mul_j",
        "_mul_sum",
        "first_pair",
        "pair_cache",
        "mul_terms",
        "quad_index",
        "quad_i",
        "quad_j",
        "quad_off",
        "quad_off_i",
        "quad_off_j",
        "even_index",
        "odd_index",
        "chunk",
        "__weakref__",
    )

    def __new__(cls, nvars: int, order: int) -> TMSpace:
        return _space(int(nvars), int(order))

    def __repr__(self) -> str:
        return f"TMSpace(nvars={self.nvars}, order={self.order})"

    @property
    def mul_sum(self) -> Any:
        """The sparse ``(P, K)`` 0/1 matrix that sums the pair products into their targets,
        made on first use (only the numpy path multiplies with it: the compiled kernels and
        the command line never import scipy.sparse for it)."""
        if self._mul_sum is None:
            import scipy.sparse as sps

            K = len(self.mul_i)
            target = np.repeat(np.arange(self.size), np.diff(np.r_[self.first_pair, K]))
            self._mul_sum = sps.csr_matrix((np.ones(K), (target, np.arange(K))), shape=(self.size, K))
        return self._mul_sum

    def __reduce__(self) -> tuple[Any, ...]:
        return (TMSpace, (self.nvars, self.order))

    def index(self, exponent: tuple[int, ...]) -> int:
        """The position of the monomial with exponent vector ``exponent``."""
        hits = np.flatnonzero(np.all(self.exponents == np.asarray(exponent), axis=1))
        if hits.size != 1:
            raise SmapError(f"no monomial {tuple(exponent)} in {self!r}")
        return int(hits[0])


@lru_cache(maxsize=None)
def _space(nvars: int, order: int) -> TMSpace:
    if nvars < 0 or order < 1:
        raise SmapError(f"TMSpace needs nvars >= 0 and order >= 1, got ({nvars}, {order})")
    if math.comb(nvars + order, order) > 5000:
        raise SmapError(f"TMSpace({nvars}, {order}) has too many monomials (> 5000)")
    sp = object.__new__(TMSpace)
    exps: list[tuple[int, ...]] = []
    starts = []
    for d in range(order + 1):
        starts.append(len(exps))
        for combo in itertools.combinations_with_replacement(range(nvars), d):
            e = [0] * nvars
            for v in combo:
                e[v] += 1
            exps.append(tuple(e))
    where = {e: i for i, e in enumerate(exps)}
    E = np.array(exps, dtype=np.int64).reshape(len(exps), nvars)
    P = len(exps)
    deg = E.sum(axis=1)
    # All pairs (i, j) whose product stays within the order, sorted by target.
    ii, jj = np.nonzero(deg[:, None] + deg[None, :] <= order)
    sums = E[ii] + E[jj]
    target = np.array([where[tuple(s)] for s in sums.tolist()], dtype=np.int64)
    perm = np.argsort(target, kind="stable")
    ii, jj, target = ii[perm], jj[perm], target[perm]
    K = len(ii)
    counts = np.bincount(target, minlength=P)
    power = np.zeros((nvars, order + 1), dtype=np.int64)
    for j in range(nvars):
        for i in range(order + 1):
            e = [0] * nvars
            e[j] = i
            power[j, i] = where[tuple(e)]
    even = np.all(E % 2 == 0, axis=1)
    rest = np.arange(P)[deg >= 2]
    quad = power[:, 2] if order >= 2 else np.zeros(0, dtype=np.int64)
    rest = rest[~np.isin(rest, quad)]
    sp.nvars = nvars
    sp.order = order
    sp.size = P
    sp.exponents = E
    sp.degree = deg
    sp.degree_starts = np.array(starts, dtype=np.int64)
    sp.degree_block_max = int(np.max(np.diff(starts + [P])))
    sp.power_index = power
    sp.mul_i = ii
    sp.mul_j = jj
    sp._mul_sum = None
    sp.mul_terms = int(counts.max())
    sp.first_pair = np.searchsorted(target, np.arange(P))
    sp.pair_cache = {}
    sp.quad_index = quad
    # Degree-2 monomials x_i x_j (i <= j, graded order): the factors, and the off-diagonal ones.
    q2 = E[starts[2] : starts[3] if order >= 3 else P] if order >= 2 else np.zeros((0, nvars), dtype=np.int64)
    qi = np.array([np.flatnonzero(e)[0] for e in q2], dtype=np.int64)
    qj = np.array([np.flatnonzero(e)[-1] for e in q2], dtype=np.int64)
    sp.quad_i, sp.quad_j = qi, qj
    sp.quad_off = np.flatnonzero(qi != qj)
    sp.quad_off_i, sp.quad_off_j = qi[sp.quad_off], qj[sp.quad_off]
    sp.even_index = rest[even[rest]]
    sp.odd_index = rest[~even[rest]]
    sp.chunk = max(16, _CHUNK_ELEMENTS // K)
    for name in ("exponents", "degree", "degree_starts", "power_index", "mul_i", "mul_j", "quad_i", "quad_j"):
        getattr(sp, name).setflags(write=False)
    return sp


def mul_coeffs(space: TMSpace, a: Array, b: Array, shape: tuple[int, ...]) -> Array:
    """Truncated product of coefficient arrays broadcast to ``(P, *shape)``.

    ``a``, ``b``: shape ``(P, *sa)``, ``(P, *sb)`` with ``len(sa) == len(sb) == len(shape)``
    (broadcastable to ``shape``).  Returns ``c`` of shape ``(P, prod(shape))``:
    ``c_t = fl(sum_{(i, j) -> t} a_i b_j)`` over the pairs with ``deg_i + deg_j <= order``,
    each a sum of at most ``space.mul_terms`` products (the caller bounds the rounding
    error and the dropped pairs).  The pair products are gathered from the broadcast
    views chunk by chunk along the first value axis (``space.chunk`` products per
    chunk), so broadcast operands are never materialized.
    """
    P = space.size
    if not shape:
        shape = (1,)
        a, b = a.reshape(P, 1), b.reshape(P, 1)
    rest = math.prod(shape[1:])
    out = np.empty((P, shape[0] * rest))
    if out.size == 0:
        return out
    mi, mj, msum = _pairs(space, a, b)
    K = len(mi)
    av = np.broadcast_to(a, (P,) + shape)
    bv = np.broadcast_to(b, (P,) + shape)
    rows = max(1, space.chunk // max(rest, 1))
    for s in range(0, shape[0], rows):
        e = min(shape[0], s + rows)
        pa = np.take(av[:, s:e], mi, axis=0)
        pb = np.take(bv[:, s:e], mj, axis=0)
        np.multiply(pa, pb, out=pa)
        out[:, s * rest : e * rest] = msum @ pa.reshape(K, -1)
    return out


def mul_coeffs_low(space: TMSpace, a: Array, b: Array) -> Array:
    """:func:`mul_coeffs` for ``order <= 2`` by explicit formulas, result ``(P, *shape)``.

    ``a``, ``b``: shape ``(P, *sa)``, ``(P, *sb)`` with ``len(sa) == len(sb)`` (numpy
    broadcasting gives ``shape``).  With ``l`` the linear and ``q`` the quadratic block:
    ``c_0 = a_0 b_0``, ``c_l = a_0 b_l + a_l b_0`` and, for ``x_i x_j``,
    ``c_q = a_0 b_q + a_q b_0 + a_i b_j (+ a_j b_i if i != j)``: exactly the products of
    the pairs of :func:`mul_coeffs` (at most ``space.mul_terms`` per coefficient, summed in
    another order, which Higham's bound eq. 3.13 allows), so the same error bound holds.
    """
    n = space.nvars
    a0, b0 = a[0], b[0]
    c0 = a0 * b0
    shape = c0.shape
    out = np.empty((space.size,) + shape)
    out[0] = c0
    if n == 0:
        return out
    al, bl = a[1 : n + 1], b[1 : n + 1]
    lin = out[1 : n + 1]
    np.multiply(a0, bl, out=lin)
    lin += al * b0
    if space.order == 1:
        return out
    quad = out[n + 1 :]
    np.multiply(a0, b[n + 1 :], out=quad)
    quad += a[n + 1 :] * b0
    quad += al[space.quad_i] * bl[space.quad_j]
    off = space.quad_off
    quad[off] += al[space.quad_off_j] * bl[space.quad_off_i]
    return out


def matmul_coeffs(space: TMSpace, a: Array, b: Array) -> Array:
    """Truncated matrix product of coefficient arrays ``(P, B, m, k) @ (P, B, k, n)``.

    Returns ``c`` of shape ``(P, B * m * n)``: ``c_t = fl(sum_{(i, j) -> t} sum_l
    a_{i,l} b_{j,l})``, each a sum of at most ``space.mul_terms * k`` products.  For
    every pair the ``k``-sums are one stacked float matrix product; the batch ``B`` is
    processed in chunks of about ``_MATMUL_CHUNK`` gathered entries.
    """
    P, B, m, k = a.shape
    n = b.shape[-1]
    out = np.empty((P, B * m * n))
    if out.size == 0:
        return out
    mi, mj, msum = _pairs(space, a, b)
    K = len(mi)
    rows = max(1, _MATMUL_CHUNK // (K * max(m * k, k * n, m * n)))
    dot = m == 1 and n == 1  # row times column: a multiply and a sum beat stacked matmul
    for s in range(0, B, rows):
        e = min(B, s + rows)
        pa = np.take(a[:, s:e], mi, axis=0)
        pb = np.take(b[:, s:e], mj, axis=0)
        if dot:
            pr = np.einsum("kbl,kbl->kb", pa[:, :, 0, :], pb[:, :, :, 0])
        else:
            pr = np.matmul(pa, pb)
        out[:, s * m * n : e * m * n] = msum @ pr.reshape(K, -1)
    return out


def _pairs(space: TMSpace, a: Array, b: Array) -> tuple[Any, Any, Any]:
    """The multiplication pairs restricted to monomials that are nonzero somewhere in ``a``
    and in ``b`` (robot chains: early links depend on few variables).  Dropping pairs
    whose product is exactly zero changes no coefficient; the patterns are cached."""
    nza = np.any(a.reshape(space.size, -1) != 0.0, axis=1)
    nzb = np.any(b.reshape(space.size, -1) != 0.0, axis=1)
    keep = nza[space.mul_i] & nzb[space.mul_j]
    keep[space.first_pair] = True  # keep one pair per target so that no row is empty
    if keep.all():
        return space.mul_i, space.mul_j, space.mul_sum
    key = keep.tobytes()
    hit = space.pair_cache.get(key)
    if hit is None:
        if len(space.pair_cache) >= 512:
            space.pair_cache.clear()
        idx = np.flatnonzero(keep)
        msum = space.mul_sum[:, idx].tocsr()
        hit = (space.mul_i[idx], space.mul_j[idx], msum)
        space.pair_cache[key] = hit
    return hit


def summary(space: TMSpace, c: Array) -> tuple[Array, Array]:
    """Upper bounds of the degree sums ``D_d = sum_{deg t = d} |c_t|`` and of ``sum_t |c_t|``.

    ``c`` has shape ``(P, *s)``; returns ``D`` of shape ``(order + 1, *s)`` and the norm of
    shape ``s``.  Since ``|x^t| <= 1`` on ``[-1, 1]^n``, the norm bounds the polynomial.
    """
    if space.nvars == 0:  # constants only: the degree blocks d >= 1 are empty
        D = np.zeros((space.order + 1,) + c.shape[1:])
        D[0] = np.abs(c[0])
        return D, D[0]
    if fused_ok(space, c.shape[1:]):
        return summary_fused(space, c)
    ac = np.abs(c)
    st = list(space.degree_starts) + [space.size]
    D = np.empty((space.order + 1,) + c.shape[1:])
    for d in range(space.order + 1):
        D[d] = np.sum(ac[st[d] : st[d + 1]], axis=0)
    D = np.maximum(up(D * sum_factor(space.degree_block_max)), BOUND_FLOOR)  # see BOUND_FLOOR
    return D, ub_sum(D, axis=0)


def ub_expr(value: Array, depth: int, products: int) -> Array:
    """Upper bound of an exact expression of nonnegative terms from its float value.

    ``value`` is the round-to-nearest evaluation of a sum-and-product expression of
    nonnegative floats (exact reals) with at most ``depth`` operations on the path from
    any input to the result and at most ``products`` products, none of which is
    afterwards multiplied by a factor above 1.  Each addition of nonnegative terms
    satisfies ``fl(x + y) >= (x + y)(1 - u)`` (subnormal sums are exact) and each
    product ``fl(x y) >= x y (1 - u) - eta / 2`` (Higham eq. 2.4 with gradual
    underflow), so by induction ``value >= (1 - u)^depth E - products eta / 2`` and
    ``E <= (value + products eta)(1 - u)^-depth``.  The addition ``w = fl(value +
    products eta)`` (nonnegative terms) gives ``value + products eta <= w (1 - u)^-1``, so
    ``E <= w (1 - u)^-(depth + 1) <= w F`` with ``F >= 1 + gamma_{depth + 1}``, and one
    rounding up of ``fl(w F)`` bounds that product: one rounding up instead of one per
    operation.  NaN (``0 * inf``) and inf become ``inf``.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        return ub_expr_raw(value, depth, products)


def ub_expr_raw(value: Array, depth: int, products: int) -> Array:
    """:func:`ub_expr` for callers that hold ``np.errstate(invalid="ignore", over="ignore")``."""
    out = up_raw(np.multiply(np.add(value, products * ETA), _expr_factor(depth + 1)))
    return np.maximum(out, BOUND_FLOOR, out=out)  # a larger bound (see BOUND_FLOOR)


def widen_raw(lo: Array, hi: Array, e: Array) -> tuple[Array, Array]:
    """``[lo - e, hi + e]`` rounded outward (``e >= 0``), as ``rounding.sub_down``/``add_up``;
    for callers that hold ``np.errstate(invalid="ignore", over="ignore")``."""
    return down_raw(np.subtract(lo, e)), up_raw(np.add(hi, e))


def rem_add_raw(alo: Array, ahi: Array, blo: Array, bhi: Array, e: Array) -> tuple[Array, Array]:
    """``[alo + blo - e, ahi + bhi + e]`` rounded outward (two roundings each, as
    ``rounding.add_down`` then ``sub_down``); caller holds the ``np.errstate`` of ``widen_raw``."""
    return widen_raw(down_raw(np.add(alo, blo)), up_raw(np.add(ahi, bhi)), e)


@lru_cache(maxsize=None)
def _expr_factor(depth: int) -> float:
    """A float ``>= 1 + gamma_depth >= (1 - u)^-depth`` (``gamma_n = n u / (1 - n u)``)."""
    return _fac(gamma(depth))


def product_error(
    space: TMSpace,
    Sa: tuple[Array, Array],
    Sb: tuple[Array, Array],
    ma: Array,
    mb: Array,
    inner: int,
) -> Array:
    """Radius (upper bound) of the remainder of a Taylor-model product (Makino & Berz 2003).

    For ``f = p_a + r_a``, ``g = p_b + r_b`` with ``|r_a| <= ma``, ``|r_b| <= mb`` and the
    truncated float product ``c`` from :func:`mul_coeffs`:
    ``|f g - c| <= sum_{d + e > order} D^a_d D^b_e + |p_a| mb + ma (|p_b| + mb)
    + gamma_M |a| |b| + K ETA``; the last two terms bound the rounding of ``c``
    (``M = mul_terms * inner`` products per coefficient, Higham eq. 3.13) and the
    dropped pairs are bounded with ``|x^t| <= 1``.  With ``inner > 1`` the arguments
    are matrices of shapes ``(..., m, inner)``, ``(..., inner, n)`` and every product
    is a nonnegative matrix product (the remainder of ``sum_l f_il g_lj``).  With
    ``inner == 1`` the whole sum is evaluated in round-to-nearest and bounded once by
    :func:`ub_expr`.
    """
    (Da, na), (Db, nb) = Sa, Sb
    k = space.order
    M = space.mul_terms * inner
    if inner == 1:
        with np.errstate(invalid="ignore", over="ignore"):
            # Tails T_e = sum_{e' >= e} D^b_e' (e = 1..k, at most k - 1 additions each),
            # then sum_d D^a_d T_{k+1-d} + na mb + ma (nb + mb) + gamma_M (na nb) + K eta.
            tail = Db[k]
            total = Da[1] * tail
            for d in range(2, k + 1):
                tail = tail + Db[k + 1 - d]
                total = total + Da[d] * tail
            total = total + na * mb
            total = total + ma * (nb + mb)
            total = total + (na * nb) * gamma(M)
            total = total + len(space.mul_i) * ETA
        # Depth: k - 1 tail additions, one product, k + 4 additions in the running sum.
        return ub_expr(total, 2 * k + 4, k + 4)
    op = ub_matmul
    # Tails T_e = sum_{e' >= e} D^b_e' for e = 1..k (at most k terms each).
    tails = up(np.cumsum(Db[:0:-1], axis=0)[::-1] * sum_factor(k))  # tails[e - 1] = T_e
    terms = [op(Da[d], tails[k - d]) for d in range(1, k + 1)]  # D^a_d * T_{k+1-d}
    terms.append(op(na, mb))
    terms.append(op(ma, ub_add(nb, mb)))
    terms.append(up(up(op(na, nb) * gamma(M)) + len(space.mul_i) * inner * ETA))
    total = terms[0]
    for t in terms[1:]:
        total = ub_add(total, t)
    return total


@lru_cache(maxsize=None)
def ball_weights(space: TMSpace) -> Array:
    """``(P,)``: for every monomial ``x^e`` of degree 3 an upper bound of ``max |x^e|`` on the
    unit ball ``|x|_2 <= 1`` (the others 1.0, unused): by Lagrange the maximum is
    ``prod (e_i / 3)^(e_i / 2)`` (1 for ``x_i^3``, ``sqrt(4/27)`` for ``x_i^2 x_j``,
    ``sqrt(1/27)`` for ``x_i x_j x_k``), whose square is rational: the float is raised
    until its exact square is at least that rational. The array is shared: not to be written."""
    out = np.ones(space.size)
    for t, e in enumerate(space.exponents):
        if int(e.sum()) != 3:
            continue
        sq = Fraction(1)
        for p in e:
            if p:
                sq *= Fraction(int(p), 3) ** int(p)
        w = float(np.sqrt(float(sq)))
        while Fraction(w) ** 2 < sq:
            w = float(next_up(w))
        out[t] = w
    return out  # writable, as every array the kernels take (a read-only one is another numba type)


def range_bound(sp: TMSpace, c: Array, rem_lo: Array, rem_hi: Array) -> tuple[Array, Array]:
    """Bounds ``lo, hi`` of the polynomial ``c`` over ``[-1, 1]^n`` plus ``[rem_lo, rem_hi]``.

    See ``TaylorModel.bound``: exact univariate linear-plus-quadratic parts, even
    monomials in ``[0, 1]``, the others in ``[-1, 1]``; rounded outward.
    """
    n = sp.nvars
    a = c[1 : n + 1]
    if sp.order >= 2:
        b = c[sp.quad_index]
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            inside = (np.abs(a) <= 2.0 * np.abs(b)) & (b != 0.0)  # vertex -a/(2b) in [-1, 1]
            vertex = div_up(ub_mul(a, a), np.where(inside, np.abs(b), 1.0))
            vertex = np.where(inside, ub_mul(vertex, 0.25), 0.0)  # |g(vertex)| = a^2 / (4|b|)
        gp, gm = a + b, b - a  # g(1), g(-1)
        neg = np.maximum(np.maximum(up(-gp), up(-gm)), np.where(b > 0.0, vertex, 0.0))
        pos = np.maximum(np.maximum(up(gp), up(gm)), np.where(b < 0.0, vertex, 0.0))
        neg = np.maximum(neg, 0.0)  # g(0) = 0: the minimum is <= 0 <= the maximum
        pos = np.maximum(pos, 0.0)
    else:
        neg = pos = np.abs(a)
    even = c[sp.even_index]
    odd_mag = ub_sum(np.abs(c[sp.odd_index]), axis=0)
    neg_t = ub_add(ub_add(ub_sum(neg, axis=0), ub_sum(np.maximum(-even, 0.0), axis=0)), odd_mag)
    pos_t = ub_add(ub_add(ub_sum(pos, axis=0), ub_sum(np.maximum(even, 0.0), axis=0)), odd_mag)
    lo = add_down(sub_down(c[0], neg_t), rem_lo)
    hi = add_up(add_up(c[0], pos_t), rem_hi)
    return lo, hi


# ----------------------------------------------------------------- fused kernels
# Compiled with numba (IEEE binary64, round to nearest, no fast-math: every operation is
# an ordinary rounded float operation, so the same a-priori error bounds hold).  Each
# kernel makes one pass over C-contiguous ``(P, N)`` arrays (one row per monomial, the
# inner loops run along a row) instead of one numpy pass per formula term, and returns
# the raw (round-to-nearest) sums of absolute values that :func:`summary` would bound:
# rows ``0..order`` the degree blocks, row ``order + 1`` all monomials.


@_njit
def _mul_low_kernel(a, b, c, sa, sb, sc, n, order, qi, qj):  # pragma: no cover - compiled
    N = c.shape[1]
    top = order + 1
    for e in range(N):
        sa[0, e] = abs(a[0, e])
        sb[0, e] = abs(b[0, e])
        v = a[0, e] * b[0, e]
        c[0, e] = v
        sc[0, e] = abs(v)
        for d in range(1, top + 1):
            sa[d, e] = 0.0
            sb[d, e] = 0.0
            sc[d, e] = 0.0
    for t in range(1, n + 1):
        for e in range(N):
            at = a[t, e]
            bt = b[t, e]
            v = a[0, e] * bt + at * b[0, e]
            c[t, e] = v
            sa[1, e] += abs(at)
            sb[1, e] += abs(bt)
            sc[1, e] += abs(v)
    nq = qi.shape[0] if order >= 2 else 0
    for q in range(nq):
        t = n + 1 + q
        i = 1 + qi[q]
        j = 1 + qj[q]
        if i != j:
            for e in range(N):
                at = a[t, e]
                bt = b[t, e]
                v = a[0, e] * bt + at * b[0, e] + a[i, e] * b[j, e] + a[j, e] * b[i, e]
                c[t, e] = v
                sa[2, e] += abs(at)
                sb[2, e] += abs(bt)
                sc[2, e] += abs(v)
        else:
            for e in range(N):
                at = a[t, e]
                bt = b[t, e]
                v = a[0, e] * bt + at * b[0, e] + a[i, e] * b[i, e]
                c[t, e] = v
                sa[2, e] += abs(at)
                sb[2, e] += abs(bt)
                sc[2, e] += abs(v)
    for d in range(order + 1):
        for e in range(N):
            if d == 0:
                sa[top, e] = sa[0, e]
                sb[top, e] = sb[0, e]
                sc[top, e] = sc[0, e]
            else:
                sa[top, e] += sa[d, e]
                sb[top, e] += sb[d, e]
                sc[top, e] += sc[d, e]


@_njit
def _add_kernel(a, b, sign, c, sc, degree):  # pragma: no cover - compiled
    P, N = c.shape
    top = sc.shape[0] - 1
    for t in range(P):
        d = degree[t]
        for e in range(N):
            v = a[t, e] + sign * b[t, e]
            c[t, e] = v
            w = abs(v)
            sc[d, e] += w
            sc[top, e] += w


@_njit
def _abs_sums_kernel(c, sc, degree):  # pragma: no cover - compiled
    P, N = c.shape
    top = sc.shape[0] - 1
    for t in range(P):
        d = degree[t]
        for e in range(N):
            w = abs(c[t, e])
            sc[d, e] += w
            sc[top, e] += w


def _flat(x: Array, shape: tuple[int, ...]) -> Array:
    """``x`` of shape ``(P, *s)`` broadcast to ``(P, *shape)`` as a C-contiguous ``(P, N)`` array
    (a view when it already is one, else one copy)."""
    P = x.shape[0]
    if x.shape[1:] == tuple(shape) and x.flags.c_contiguous:
        return x.reshape(P, -1)
    return np.ascontiguousarray(np.broadcast_to(x, (P,) + tuple(shape))).reshape(P, -1)


@lru_cache(maxsize=None)
def _sum_factors(space: TMSpace) -> Array:
    """Per-row factors of raw sums ``(S_0 .. S_order, S_total)``: ``sum_factor`` of their term counts."""
    f = np.full(space.order + 2, sum_factor(space.degree_block_max))
    f[-1] = sum_factor(space.size)
    f.setflags(write=False)
    return f


def fused_ok(space: TMSpace, shape: tuple[int, ...]) -> bool:
    """Whether the fused (numba) kernels are available."""
    return HAVE_NUMBA


def mul_low_fused(space: TMSpace, a: Array, b: Array, shape: tuple[int, ...]) -> tuple[Array, Array]:
    """:func:`mul_coeffs_low` in one pass, with the raw degree sums of ``a``, ``b`` and the result.

    ``a``, ``b``: shape ``(P, *sa)``, ``(P, *sb)`` broadcastable to ``(P, *shape)``,
    ``space.order <= 2``.  Returns ``c`` of shape ``(P, *shape)`` (the same float formulas
    as :func:`mul_coeffs_low`) and ``S`` of shape ``(3, order + 2, *shape)``: for ``a``,
    ``b`` (at the broadcast shape) and ``c``, the round-to-nearest sums of
    ``|coefficient|`` over each degree block (rows ``0..order``, at most
    ``degree_block_max`` terms each) and over all monomials (row ``order + 1``, the sum
    of the block sums).  :func:`raw_summary` turns a row set into :func:`summary`
    bounds; :func:`product_error_raw` uses them directly.
    """
    P, k = space.size, space.order
    shape = tuple(shape)
    A, B = _flat(a, shape), _flat(b, shape)
    N = A.shape[1]
    c = np.empty((P, N))
    S = np.empty((3, k + 2, N))
    _mul_low_kernel(A, B, c, S[0], S[1], S[2], space.nvars, k, space.quad_i, space.quad_j)
    return c.reshape((P,) + shape), S.reshape((3, k + 2) + shape)


def raw_summary(space: TMSpace, S: Array) -> tuple[Array, Array]:
    """:func:`summary` upper bounds ``(D, norm)`` from raw sums ``S`` of shape ``(order + 2, *s)``."""
    k = space.order
    B = up(S * _sum_factors(space).reshape((k + 2,) + (1,) * (S.ndim - 1)))
    np.maximum(B, BOUND_FLOOR, out=B)  # a larger bound (see BOUND_FLOOR)
    return B[: k + 1], B[k + 1]


def product_error_raw(space: TMSpace, Sa: Array, Sb: Array, ma: Array, mb: Array) -> Array:
    """:func:`product_error` (``inner = 1``) from the raw sums of :func:`mul_low_fused`.

    The same expression, evaluated in round-to-nearest with the raw sums in place of the
    rounded-up degree sums: every leaf is an exact ``|a_t|``, ``|b_t|``, ``ma``, ``mb`` or
    constant, the raw sums add at most ``degree_block_max - 1 + order <= P + order``
    operations to each path, so :func:`ub_expr` with depth ``P + 3 order + 4`` bounds it.
    """
    k = space.order
    M = space.mul_terms
    Da, na, Db, nb = Sa[: k + 1], Sa[k + 1], Sb[: k + 1], Sb[k + 1]
    with np.errstate(invalid="ignore", over="ignore"):
        tail = Db[k]
        total = Da[1] * tail
        for d in range(2, k + 1):
            tail = tail + Db[k + 1 - d]
            total += Da[d] * tail
        total += na * mb
        total += ma * (nb + mb)
        total += (na * nb) * gamma(M)
        total += len(space.mul_i) * ETA
        return ub_expr_raw(total, space.size + 3 * k + 4, k + 4)


def add_fused(
    space: TMSpace, a: Array, b: Array, shape: tuple[int, ...], sign: float = 1.0
) -> tuple[Array, Array]:
    """``c = fl(a + sign b)`` (``sign`` = +-1, exact) in one pass, with the raw sums of ``|c_t|``
    (shape ``(order + 2, *shape)``, rows as in :func:`mul_low_fused`; the last row sums
    each ``|c_t|`` directly, at most ``P - 1`` additions on a path)."""
    P, k = space.size, space.order
    shape = tuple(shape)
    A, B = _flat(a, shape), _flat(b, shape)
    c = np.empty(A.shape)
    S = np.zeros((k + 2, A.shape[1]))
    _add_kernel(A, B, float(sign), c, S, space.degree)
    return c.reshape((P,) + shape), S.reshape((k + 2,) + shape)


def summary_fused(space: TMSpace, c: Array) -> tuple[Array, Array]:
    """:func:`summary` in one pass over ``c``."""
    shape = c.shape[1:]
    C = _flat(c, shape)
    S = np.zeros((space.order + 2, C.shape[1]))
    _abs_sums_kernel(C, S, space.degree)
    return raw_summary(space, S.reshape((space.order + 2,) + shape))


# ------------------------------------------------ helpers shared by taylor and taylor_ops
def _lift(c: Array, nd: int) -> Array:
    """``c`` of shape ``(P, *s)`` with unit axes inserted after the monomial axis so that
    it has ``nd`` value axes (numpy broadcasting aligns the value axes from the right)."""
    extra = nd - (c.ndim - 1)
    if extra <= 0:
        return c
    return c.reshape((c.shape[0],) + (1,) * extra + c.shape[1:])


def _widen(lo: Array, hi: Array, e: Array) -> tuple[Array, Array]:
    """``[lo - e, hi + e]`` rounded outward (``e >= 0``)."""
    return sub_down(lo, e), add_up(hi, e)


def _summary(t: Any) -> tuple[Array, Array]:
    """Degree sums and norm of ``t`` (upper bounds, ``taylor_space.summary``), memoized on ``t``.

    An operation that can bound the summary of its result from those of its operands
    without a pass over the coefficients leaves a function under ``"summary_fn"``
    (evaluated here on first use; see ``taylor._derive_summary``).
    """
    memo = t._memo
    got = memo.get("summary")
    if got is None:
        fn = memo.pop("summary_fn", None)
        got = fn() if fn is not None else summary(t.space, t.coeffs)
        memo["summary"] = got
    return got
