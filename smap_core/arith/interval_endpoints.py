"""Endpoint kernels of interval arithmetic on raw ``lo, hi`` float arrays (numpy path).

Each kernel takes and returns bare arrays, so that ``interval.Interval`` can evaluate it
in cache-sized slices (``interval._elementwise``) and swap in its compiled twin
(``interval_kernels``), which is tested bit for bit against it. Every bound is rounded
outward through ``smap_core.arith.rounding`` (its ``*_raw`` forms, which assume the
caller's ``np.errstate``); no kernel rounds by itself.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smap_core.arith import rounding as rnd

Array = NDArray[np.float64]


def _add_k(alo: Array, ahi: Array, blo: Array, bhi: Array) -> tuple[Array, Array]:
    """``[alo, ahi] + [blo, bhi]``."""
    return rnd.down_raw(np.asarray(alo + blo)), rnd.up_raw(np.asarray(ahi + bhi))


def _sub_k(alo: Array, ahi: Array, blo: Array, bhi: Array) -> tuple[Array, Array]:
    """``[alo, ahi] - [blo, bhi] = [down(alo - bhi), up(ahi - blo)]`` (IEEE ``a - b`` is
    ``a + (-b)`` exactly, so this equals ``_add_k`` of the negated, swapped bounds)."""
    return rnd.down_raw(np.asarray(alo - bhi)), rnd.up_raw(np.asarray(ahi - blo))


def _square_k(lo: Array, hi: Array) -> tuple[Array, Array]:
    """``[mig^2, mag^2]`` rounded outward (``mig`` is 0 where ``0`` is in the interval)."""
    alo = np.abs(lo)
    ahi = np.abs(hi)
    mig = np.where((lo <= 0.0) & (hi >= 0.0), 0.0, np.minimum(alo, ahi))
    mag = np.maximum(alo, ahi)
    return np.maximum(rnd.down_raw(np.asarray(mig * mig)), 0.0), rnd.up_raw(np.asarray(mag * mag))


def _mul_k(alo: Array, ahi: Array, blo: Array, bhi: Array) -> tuple[Array, Array]:
    """Hull of the four endpoint products, rounded outward (Moore 1966)."""
    p1 = np.asarray(alo * blo)
    p2 = alo * bhi
    p3 = ahi * blo
    p4 = ahi * bhi
    lo = np.asarray(np.fmin(p1, p2))
    np.fmin(lo, p3, out=lo)
    np.fmin(lo, p4, out=lo)
    hi = np.fmax(p1, p2, out=p1)
    np.fmax(hi, p3, out=hi)
    np.fmax(hi, p4, out=hi)
    return rnd.down_raw(lo), rnd.up_raw(hi)


def _mul_point_k(alo: Array, ahi: Array, c: Array) -> tuple[Array, Array]:
    """``[alo, ahi] * c`` for exact reals ``c``."""
    p1 = np.asarray(alo * c)
    p2 = ahi * c
    lo = np.asarray(np.fmin(p1, p2))
    hi = np.fmax(p1, p2, out=p1)
    return rnd.down_raw(lo), rnd.up_raw(hi)


def _div_k(alo: Array, ahi: Array, blo: Array, bhi: Array) -> tuple[Array, Array]:
    """Hull of the four endpoint quotients, rounded outward; entire where 0 is in the divisor."""
    q1 = alo / blo
    q2 = alo / bhi
    q3 = ahi / blo
    q4 = ahi / bhi
    lo = rnd.down_raw(np.asarray(np.fmin(np.fmin(q1, q2), np.fmin(q3, q4))))
    hi = rnd.up_raw(np.asarray(np.fmax(np.fmax(q1, q2), np.fmax(q3, q4))))
    zero = (blo <= 0.0) & (bhi >= 0.0)
    if zero.any():
        # 0 in the divisor: the quotient set is unbounded (or undefined) -> entire line
        lo = np.where(zero, -np.inf, lo)
        hi = np.where(zero, np.inf, hi)
    return lo, hi


def _pow_nonneg(x: Array, n: int, rounder: Any) -> Array:
    """``x^n`` for ``x >= 0``, rounded with ``rounder`` after each product (monotone)."""
    result: Array | None = None
    base = x
    while True:
        if n & 1:
            result = base if result is None else rounder(result * base)
        n >>= 1
        if not n:
            break
        base = rounder(base * base)
    assert result is not None
    if rounder is rnd.down:
        return np.maximum(result, 0.0)
    return result


def _trig_k(lo: Array, hi: Array, shift: float) -> tuple[Array, Array]:
    """Range of ``cos(x - shift * pi)`` over ``[lo, hi]``: cos for shift 0, sin for 0.5."""
    with np.errstate(invalid="ignore", over="ignore"):
        # rigorous L <= lo/pi - shift and H >= hi/pi - shift: critical points j pi + shift pi
        L = rnd.div_pi_down(lo, shift)
        H = rnd.div_pi_up(hi, shift)
        jlo = np.ceil(L)
        jhi = np.floor(H)
        half = jlo * 0.5
        jlo_even = np.floor(half) == half
        has_two = jhi > jlo
        has_one = jhi >= jlo
        has_max = has_one & (has_two | jlo_even)  # an even j: a maximum (value 1)
        has_min = has_one & (has_two | ~jlo_even)  # an odd j: a minimum (value -1)
        if shift:
            f_lo = np.sin(lo)
            f_hi = np.sin(hi)
        else:
            f_lo = np.cos(lo)
            f_hi = np.cos(hi)
        rlo = rnd.lib_down(np.minimum(f_lo, f_hi))
        rhi = rnd.lib_up(np.maximum(f_lo, f_hi))
    # a critical point inside: the bound is +-1 (arithmetic blend instead of np.where,
    # which is slow on random masks; the clamp to [-1, 1] is exact)
    rlo = np.maximum(rlo - 4.0 * has_min, -1.0)
    rhi = np.minimum(rhi + 4.0 * has_max, 1.0)
    if lo.size and max(-np.min(lo), np.max(hi)) > rnd.SIN_COS_MAX_ARG:
        # beyond SIN_COS_MAX_ARG (and at infinite bounds) the library is not trusted
        big = np.maximum(np.abs(lo), np.abs(hi)) > rnd.SIN_COS_MAX_ARG
        rlo = np.where(big, -1.0, rlo)
        rhi = np.where(big, 1.0, rhi)
    return rlo, rhi


def _corner_products(alo: Array, ahi: Array, blo: Array, bhi: Array | None) -> tuple[Array, Array]:
    """Min and max of the nearest-rounded endpoint products (not yet rounded outward)."""
    with np.errstate(invalid="ignore", over="ignore"):
        if bhi is None:  # exact real factor
            p1 = alo * blo
            p2 = ahi * blo
            return np.fmin(p1, p2), np.fmax(p1, p2, out=p1)
        p1 = alo * blo
        p2 = alo * bhi
        p3 = ahi * blo
        p4 = ahi * bhi
        lo = np.fmin(p1, p2)
        np.fmin(lo, p3, out=lo)
        np.fmin(lo, p4, out=lo)
        hi = np.fmax(p1, p2, out=p1)
        np.fmax(hi, p3, out=hi)
        np.fmax(hi, p4, out=hi)
    return lo, hi


def _matmul_midrad_k(am: Array, ar: Array, bm: Array, br: Array) -> tuple[Array, Array]:
    """Rump's midpoint-radius product of ``am +- ar`` and ``bm +- br`` with the a-priori
    error bound (see ``interval.matmul``)."""
    k = am.shape[-1]
    g = rnd.matmul_gamma(k)
    abs_am = np.abs(am)
    abs_bm = np.abs(bm)
    with np.errstate(invalid="ignore", over="ignore"):
        cm = am @ bm
        # |Am| (g |Bm| + Br) + Ar (|Bm| + Br): exact value <= these rounded-up operands
        r1 = abs_am @ rnd.up(rnd.up(g * abs_bm) + br)
        r2 = ar @ rnd.up(abs_bm + br)
        r = rnd.up(r1 + r2)
        r = rnd.up(r * (1.0 + 2.0 * g))  # fl(X @ Y) of nonnegatives underestimates by <= 1 - gamma_k
        r = rnd.up(r + 3.0 * k * rnd.ETA)  # underflowed products in the three real products
        lo = rnd.down(cm - r)
        hi = rnd.up(cm + r)
    return lo, hi


def _matmul_compiled_k(a: Any, b: Any, min_size: int) -> tuple[Array, Array] | None:
    """The inf-sup product by the compiled kernels (``interval_kernels.matmul_infsup``): the
    same products, min/max, left-to-right sums and error terms as ``interval._matmul_infsup``,
    bit for bit. An operand is ``(lo, hi)`` or an exact float array. None where they do not
    apply (a product of fewer than ``min_size`` scalar products, an inner dimension beyond
    the slice sums of ``rounding._sums``, or float operands that are not exact float64)."""
    sa = a[0].shape if isinstance(a, tuple) else np.shape(a)
    sb = b[0].shape if isinstance(b, tuple) else np.shape(b)
    k = sa[-1]
    batch = tuple(np.broadcast_shapes(sa[:-2], sb[:-2]))
    work = math.prod(batch) * sa[-2] * k * sb[-1]
    if work < min_size or not 2 <= k <= 16:
        return None
    ops = []
    for x in (a, b):
        if not isinstance(x, tuple):
            x = np.asarray(x)
            if x.dtype != np.float64:
                return None
        ops.append(x)
    from smap_core.arith import interval_kernels as ik

    f = rnd.sum_error_factor(k, rnd.EPS)
    return ik.matmul_infsup(ops[0], ops[1], batch, f, k * rnd.ETA)
