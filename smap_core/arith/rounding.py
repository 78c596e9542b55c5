"""Directed rounding: the one module of smap where interval endpoints are rounded.

numpy computes in IEEE 754 binary64 with round-to-nearest-even.  For a basic operation
``r = fl(a op b)`` (``op`` in ``+ - * /``, and ``sqrt``, all correctly rounded) the true
result ``T`` lies within half a spacing of ``r``: ``|T - r| <= spacing(r) / 2``, where
``spacing(r)`` is the gap between ``r`` and its neighbour away from zero (``2^-1074``
in the subnormal range; additions of subnormals are exact).  Moving ``r`` outward by at
least one spacing therefore gives a rigorous bound.  This module provides:

``down(x)``, ``up(x)``
    the bounds used throughout: ``x - (|x| * 2^-52 + ETA)`` and
    ``x + (|x| * 2^-52 + ETA)``, evaluated in round-to-nearest, with the absolute term
    ``ETA = 2^-960`` (any ``ETA >= 2^-1074`` is sound; see ``ETA`` for why it is larger
    than the smallest subnormal).  *Proof* that
    ``down(x) <= x - spacing(x)`` (``up`` is symmetric): let ``t = fl(fl(|x| 2^-52) +
    ETA)``.  For ``|x| >= 2^-970`` the scaling is exact and ``t >= |x| 2^-52 >=
    spacing(x)``; for smaller ``|x|`` the scaling loses at most ``2^-1075`` so that
    still ``t >= |x| 2^-52 + 2^-1075 >= spacing(x)``.  Hence ``x - t <= x - spacing(x)``,
    a representable number, and rounding to nearest is monotone, so
    ``fl(x - t) <= x - spacing(x)``.  The bound moves by one or two ulps for ``|x| >=
    2^-850`` (by at most ``2 (|x| 2^-52 + ETA)`` below; never zero)
    and costs five cheap in-place passes, two to four times faster than
    ``np.nextafter`` here.  ``down_raw``/``up_raw`` are the same without their own
    ``np.errstate`` (for callers that hold one); on C-contiguous arrays they run the
    same operations (``down1``/``up1`` per element) in one compiled pass (numba,
    ``fastmath=False``: no contraction into FMA, bit-identical, tested), several times
    faster on the small arrays of the Taylor-model remainders.
    A NaN (from ``inf - inf``, e.g. ``down(inf)``) becomes the trivial bound ``-inf``
    (``+inf`` for ``up``), so an overflow can only loosen a bound, never falsify it.

``next_down(x)``, ``next_up(x)``
    exactly one ulp, ``np.nextafter`` toward -inf / +inf (reference implementation,
    tighter, slower).

``add_down`` ... ``div_up``, ``sqrt_down``, ``sqrt_up``
    the rounded basic operations: ``down(fl(a op b))`` and ``up(fl(a op b))``.

``lib_down(x)``, ``lib_up(x)``
    bounds for results of the library functions ``np.sin``, ``np.cos``, ``np.exp``,
    which are *not* correctly rounded.  glibc documents at most 1 ulp for sin, cos and
    exp in binary64 (glibc manual, "Errors in Math Functions"); numpy's SIMD kernels
    (SVML on AVX-512, when numpy uses them) document at most 4 ulp.  We widen by
    ``LIB_REL = 2^-48`` relative (at least 16 ulp, four times the worst documented
    error) plus ``LIB_ABS`` absolute (``2^-64`` for sin and cos).  smap trusts library
    sin/cos only for ``|x| <= SIN_COS_MAX_ARG = 2^20``; larger arguments get the trivial
    range ``[-1, 1]`` in ``smap_core.arith.interval``.

    Why these margins hold for sin and cos.  The documented bound is *relative to the
    result*, for every argument: it presumes a correctly reduced argument ``x - k pi/2``
    (glibc reduces with pi/2 carried to far more than double precision, and by
    Payne-Hanek for huge ``x``).  The hard arguments are the doubles next to multiples
    of pi/2, where the result is tiny and a sloppy reduction would be wrong in its
    leading digits.  An exhaustive search over all 667,544 multiples ``k pi/2`` in
    ``(0, 2^20]`` (arb, 200 bits) finds the smallest nonzero ``|sin x|``, ``|cos x|`` of
    a double there to be ``6.19e-19 ~ 2^-60.49``, at ``x = 0x1.6c6cbc45dc8dep+5``
    (``k = 29``; its doublings up to ``k = 3712`` follow, then ``k = 204551``).  Measured
    on the installed numpy at the nearest double to every such multiple and at both its
    neighbours (2,002,632 arguments): at most 0.56 ulp of error, i.e. the library's
    reductions are correct, and the relative widening alone covers them with a 28-fold
    reserve.  The absolute ``2^-64`` is a second, independent reserve: it is below a
    tenth of the smallest nonzero result, and it would cover on its own a reduction
    whose absolute error is under ``2^-64`` -- for ``|k| <= 2^19.35`` that means pi/2
    carried to about 84 bits, *not* 64 (with a 64-bit pi the error near ``2^20`` would
    reach ``2^-45``).  So the margin rests on the library's measured accuracy at the
    worst cases, not on a reduction of fixed precision.  The proof is then the same as
    for ``down``: the widening exceeds the error by more than the spacing of the
    result.  ``tests/arith/test_rounding.py`` checks these margins against python-flint
    ``arb`` balls on the installed numpy: random arguments up to ``2^20``, the worst
    cases above, ``+-2^20`` and its neighbours, the largest multiple of pi/2 below it
    (the exhaustive search and sweep run as a ``slow`` test), and likewise for the sin
    and cos that the compiled kernels call (``smap_core.arith.interval_kernels``: numba
    lowers ``math.sin`` / ``math.cos`` to the C library's functions, without SVML here;
    on this build they return the same bits as ``np.sin`` / ``np.cos``).

``sum_down(x, axis)``, ``sum_up(x, axis)``
    error-bounded summation.  For *any* order of summation of ``n`` terms
    (numpy's pairwise sum, BLAS, ...), ``|fl(sum x) - sum x| <= gamma_{n-1} sum |x|``
    with ``gamma_k = k u / (1 - k u)``, ``u = 2^-53`` (Higham, *Accuracy and Stability
    of Numerical Algorithms*, 2nd ed., eq. 4.4; underflow adds nothing since subnormal
    additions are exact).  The computed ``S = fl(sum |x|)`` underestimates ``sum |x|``
    by at most the factor ``1 - gamma_{n-1}``; ``sum_gamma(n)`` folds that in.  So
    ``sum_down = down(s - up(S * g))`` with ``g = sum_gamma(n)`` and ``s = fl(sum x)``.
    Optional ``rel`` / ``abs_per_term`` fold the terms' own rounding error into the bound
    (used by the interval matrix product).

``div_pi_down(x, shift)``, ``div_pi_up(x, shift)``
    rigorous bounds of ``x / pi - shift`` (used to locate the extrema of sin and cos).

``gamma(n)``, ``sum_gamma(n)``, ``matmul_gamma(k)``
    upper bounds of Higham's ``gamma_n`` and the factors used for sums and products.

``down1``, ``up1``, ``lib_down1``, ``lib_up1``, ``div_pi_down1``, ``div_pi_up1``
    the same formulas for one Python float, operation for operation (so bit-identical to
    the array forms: the same sequence of correctly rounded operations, and NaN mapped the
    same way).  They are plain Python; ``smap_core.arith.interval_kernels`` compiles them with
    numba (``fastmath=False``: no reassociation, no FMA contraction, IEEE NaN and
    subnormal semantics), which is how the compiled interval kernels round.

Nothing outside this module moves a bound; ``smap_core.arith.interval`` and
``smap_core.arith.taylor`` call these functions.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ETA",
    "LIB_ABS_EXP",
    "LIB_ABS_TRIG",
    "LIB_REL",
    "MAX",
    "SIN_COS_MAX_ARG",
    "U",
    "add_down",
    "add_up",
    "div_down",
    "div_pi_down",
    "div_pi_up",
    "div_pi_down1",
    "div_pi_up1",
    "div_up",
    "down",
    "down1",
    "down_raw",
    "gamma",
    "lib_down",
    "lib_down1",
    "lib_up",
    "lib_up1",
    "matmul_gamma",
    "mul_down",
    "mul_up",
    "next_down",
    "next_up",
    "sqrt_down",
    "sqrt_up",
    "sub_down",
    "sub_up",
    "sum_down",
    "sum_gamma",
    "sum_up",
    "up1",
]

Array = NDArray[np.float64]

U = 2.0**-53
"""Unit roundoff of binary64, round to nearest."""
EPS = 2.0**-52
"""Relative step used by ``down``/``up`` (one ulp of 1.0)."""
ETA = 2.0**-960
"""The absolute term of ``down``/``up`` (about 1.1e-289): it covers the error of a result
that underflowed (at most 2^-1075, half the smallest subnormal), and it is chosen larger
than that, a normal number whose products with factors above 2^-62 stay normal, so that
rounding a zero or a tiny result never makes a subnormal: subnormal operands cost about a
hundred cycles each on x86 (microcode assists), and the structural zeros of the robot's
matrices, each rounded to ``[-ETA, ETA]``, had made the interval elimination at points
four times slower with ETA = 2^-1074. Raising an upper bound keeps it an upper bound
(as ``taylor_space.BOUND_FLOOR``)."""
MAX = float(np.finfo(np.float64).max)
"""Largest finite binary64."""

LIB_REL = 2.0**-48
"""Relative widening for library sin/cos/exp results (>= 16 ulp; see module docstring)."""
LIB_ABS_TRIG = 2.0**-64
"""Absolute widening for library sin/cos results: a reserve below a tenth of the smallest
nonzero ``|sin x|``, ``|cos x|`` of a double ``|x| <= 2^20`` (2^-60.49; module docstring)."""
LIB_ABS_EXP = 2.0**-1070
"""Absolute widening for library exp results (covers subnormal results)."""
SIN_COS_MAX_ARG = 2.0**20
"""Largest |argument| for which library sin/cos values are trusted (beyond: [-1, 1])."""


def _f64(x: ArrayLike) -> Array:
    return np.asarray(x, dtype=np.float64)


def down_raw(x: Array) -> Array:
    """``down`` for a float64 ndarray, without its own ``np.errstate``.

    The caller must hold ``np.errstate(invalid="ignore", over="ignore")`` (``inf - inf``
    is silenced there, not prevented); ``smap_core.arith.interval`` enters it once per
    operation instead of once per bound.
    """
    if _DOWN_FLAT is not None and x.dtype == np.float64 and x.flags.c_contiguous:
        out = np.empty(x.shape)
        _DOWN_FLAT(x.reshape(-1), out.reshape(-1))
        return out
    t = np.abs(x, out=np.empty(x.shape))
    np.multiply(t, EPS, out=t)
    np.add(t, ETA, out=t)
    np.subtract(x, t, out=t)
    np.fmax(t, -np.inf, out=t)  # NaN (inf - inf) -> -inf: the trivial lower bound
    return t


def up_raw(x: Array) -> Array:
    """``up`` for a float64 ndarray, without its own ``np.errstate`` (see ``down_raw``)."""
    if _UP_FLAT is not None and x.dtype == np.float64 and x.flags.c_contiguous:
        out = np.empty(x.shape)
        _UP_FLAT(x.reshape(-1), out.reshape(-1))
        return out
    t = np.abs(x, out=np.empty(x.shape))
    np.multiply(t, EPS, out=t)
    np.add(t, ETA, out=t)
    np.add(x, t, out=t)
    np.fmin(t, np.inf, out=t)  # NaN (-inf + inf) -> +inf: the trivial upper bound
    return t


def down(x: ArrayLike) -> Array:
    """A lower bound of every real within half a spacing of ``x``: ``<= x - spacing(x)``.

    Inclusion: if ``x = fl(T)`` for a correctly rounded operation with true result
    ``T``, then ``down(x) <= T``.  NaN maps to ``-inf``.  Proof in the module docstring.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        return down_raw(_f64(x))


def up(x: ArrayLike) -> Array:
    """An upper bound of every real within half a spacing of ``x``: ``>= x + spacing(x)``.

    Inclusion: if ``x = fl(T)`` for a correctly rounded operation, then ``up(x) >= T``.
    NaN maps to ``+inf``.  Proof in the module docstring.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        return up_raw(_f64(x))


def next_down(x: ArrayLike) -> Array:
    """The next binary64 toward -inf (exactly one ulp; ``np.nextafter``)."""
    return np.asarray(np.nextafter(_f64(x), -np.inf))


def next_up(x: ArrayLike) -> Array:
    """The next binary64 toward +inf (exactly one ulp; ``np.nextafter``)."""
    return np.asarray(np.nextafter(_f64(x), np.inf))


def add_down(a: ArrayLike, b: ArrayLike) -> Array:
    """Lower bound of ``a + b`` (exact reals ``a``, ``b``)."""
    with np.errstate(invalid="ignore", over="ignore"):
        return down(np.add(a, b))


def add_up(a: ArrayLike, b: ArrayLike) -> Array:
    """Upper bound of ``a + b``."""
    with np.errstate(invalid="ignore", over="ignore"):
        return up(np.add(a, b))


def sub_down(a: ArrayLike, b: ArrayLike) -> Array:
    """Lower bound of ``a - b``."""
    with np.errstate(invalid="ignore", over="ignore"):
        return down(np.subtract(a, b))


def sub_up(a: ArrayLike, b: ArrayLike) -> Array:
    """Upper bound of ``a - b``."""
    with np.errstate(invalid="ignore", over="ignore"):
        return up(np.subtract(a, b))


def mul_down(a: ArrayLike, b: ArrayLike) -> Array:
    """Lower bound of ``a * b`` (``0 * inf`` gives NaN, hence ``-inf``)."""
    with np.errstate(invalid="ignore", over="ignore"):
        return down(np.multiply(a, b))


def mul_up(a: ArrayLike, b: ArrayLike) -> Array:
    """Upper bound of ``a * b``."""
    with np.errstate(invalid="ignore", over="ignore"):
        return up(np.multiply(a, b))


def div_down(a: ArrayLike, b: ArrayLike) -> Array:
    """Lower bound of ``a / b`` for ``b != 0``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return down(np.divide(a, b))


def div_up(a: ArrayLike, b: ArrayLike) -> Array:
    """Upper bound of ``a / b`` for ``b != 0``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return up(np.divide(a, b))


def sqrt_down(x: ArrayLike) -> Array:
    """Lower bound of ``sqrt(x)`` for ``x >= 0`` (IEEE sqrt is correctly rounded), >= 0."""
    return np.maximum(down(np.sqrt(x)), 0.0)


def sqrt_up(x: ArrayLike) -> Array:
    """Upper bound of ``sqrt(x)`` for ``x >= 0``."""
    return up(np.sqrt(x))


def lib_down(x: ArrayLike, abs_margin: float = LIB_ABS_TRIG) -> Array:
    """Lower bound of ``f(a)`` given ``x = np.f(a)`` for f in sin, cos, exp.

    ``fl(x - (|x| LIB_REL + abs_margin))``: the widening is at least 16 ulp of ``x``
    (four times the worst documented library error, see the module docstring) and the
    subtraction's own rounding (half an ulp of the result) stays well inside that
    slack.  NaN (from ``inf - inf``) maps to ``-inf``.
    """
    x = _f64(x)
    t = np.empty(x.shape)
    with np.errstate(invalid="ignore", over="ignore"):
        np.abs(x, out=t)
        np.multiply(t, LIB_REL, out=t)
        np.add(t, abs_margin, out=t)
        np.subtract(x, t, out=t)
        np.fmax(t, -np.inf, out=t)
    return t


def lib_up(x: ArrayLike, abs_margin: float = LIB_ABS_TRIG) -> Array:
    """Upper bound of ``f(a)`` given ``x = np.f(a)`` for f in sin, cos, exp."""
    x = _f64(x)
    t = np.empty(x.shape)
    with np.errstate(invalid="ignore", over="ignore"):
        np.abs(x, out=t)
        np.multiply(t, LIB_REL, out=t)
        np.add(t, abs_margin, out=t)
        np.add(x, t, out=t)
        np.fmin(t, np.inf, out=t)
    return t


_INV_PI = float(1.0 / np.pi)


def div_pi_down(x: ArrayLike, shift: float = 0.0) -> Array:
    """A lower bound of ``x / pi - shift`` for finite ``x`` and ``0 <= shift <= 1``.

    ``p = fl(x c)`` with ``c = fl(1/pi)``: ``|c - 1/pi| <= 2^-55``, so
    ``|p - x/pi| <= |p| 2^-51 + 2^-1075``; ``s = fl(p - shift)`` errs by at most
    ``u (|p| + shift)``; the final subtraction of ``t = (|p| + shift) 2^-50 + 2^-1074``
    errs by at most ``u (|p| + shift)(1 + 2^-49)``.  The sum of these errors is below
    ``t``, so ``fl(s - t) <= x/pi - shift``.
    """
    p = np.multiply(_f64(x), _INV_PI)
    t = np.asarray(np.abs(p))
    if shift:
        s = p - shift
        t += shift
    else:
        s = p
    t *= 2.0**-50
    t += ETA
    return np.subtract(s, t, out=t)


def div_pi_up(x: ArrayLike, shift: float = 0.0) -> Array:
    """An upper bound of ``x / pi - shift`` for finite ``x`` (see ``div_pi_down``)."""
    p = np.multiply(_f64(x), _INV_PI)
    t = np.asarray(np.abs(p))
    if shift:
        s = p - shift
        t += shift
    else:
        s = p
    t *= 2.0**-50
    t += ETA
    return np.add(s, t, out=t)


# ----------------------------------------------------------------- scalar forms (compiled)
# Each mirrors its array form above operation for operation; ``x != x`` is the NaN test
# (``np.fmax(t, -inf)`` maps NaN to -inf and keeps every other value).
def down1(x: float) -> float:
    """``down`` for one float: ``fl(x - fl(fl(|x| 2^-52) + 2^-1074))``, NaN -> ``-inf``."""
    r = x - (abs(x) * EPS + ETA)
    return -math.inf if r != r else r


def up1(x: float) -> float:
    """``up`` for one float: ``fl(x + fl(fl(|x| 2^-52) + 2^-1074))``, NaN -> ``+inf``."""
    r = x + (abs(x) * EPS + ETA)
    return math.inf if r != r else r


def lib_down1(x: float, abs_margin: float) -> float:
    """``lib_down`` for one float (a library sin/cos/exp value ``x``)."""
    r = x - (abs(x) * LIB_REL + abs_margin)
    return -math.inf if r != r else r


def lib_up1(x: float, abs_margin: float) -> float:
    """``lib_up`` for one float."""
    r = x + (abs(x) * LIB_REL + abs_margin)
    return math.inf if r != r else r


def div_pi_down1(x: float, shift: float) -> float:
    """``div_pi_down`` for one finite float: a lower bound of ``x / pi - shift``."""
    p = x * _INV_PI
    t = abs(p)
    s = p
    if shift != 0.0:
        s = p - shift
        t = t + shift
    t = t * 2.0**-50
    t = t + ETA
    return s - t


def div_pi_up1(x: float, shift: float) -> float:
    """``div_pi_up`` for one finite float: an upper bound of ``x / pi - shift``."""
    p = x * _INV_PI
    t = abs(p)
    s = p
    if shift != 0.0:
        s = p - shift
        t = t + shift
    t = t * 2.0**-50
    t = t + ETA
    return s + t


def _float_up(x: float, steps: int = 2) -> float:
    for _ in range(steps):
        x = math.nextafter(x, math.inf)
    return x


def gamma(n: int) -> float:
    """An upper bound of ``gamma_n = n u / (1 - n u)`` (Higham, eq. 3.8); ``inf`` if nu >= 1/2."""
    if n <= 0:
        return 0.0
    nu = n * U
    if nu >= 0.5:
        return math.inf
    return _float_up(nu / (1.0 - nu), 4)


def sum_gamma(n: int) -> float:
    """Factor ``g`` with ``|fl(sum x) - sum x| <= g * fl(sum |x|)`` for ``n`` terms.

    ``gamma_{n-1} sum|x| <= gamma_{n-1} / (1 - gamma_{n-1}) * fl(sum |x|)`` (the computed
    sum of nonnegative terms is at least ``(1 - gamma_{n-1})`` times the exact one).
    """
    g = gamma(max(n - 1, 0))
    if g == 0.0:
        return 0.0
    if g >= 0.5:
        return math.inf
    return _float_up(g / (1.0 - g), 4)


def matmul_gamma(k: int) -> float:
    """Factor ``g`` for a product with inner dimension ``k`` of nonnegative-bounded terms.

    For ``C = fl(A @ B)`` in any order, with or without FMA:
    ``|C - A B| <= gamma_k |A| |B|`` (Higham, eq. 3.13) plus ``k * 2^-1075`` per entry
    for underflowed products; and ``fl(|A| @ |B|) >= (1 - gamma_k) |A| |B|``.  Hence
    ``|C - A B| <= g * fl(|A| @ |B|) + k * ETA`` with ``g = gamma_k / (1 - gamma_k)``.
    """
    g = gamma(k)
    if g >= 0.5:
        return math.inf
    return _float_up(g / (1.0 - g), 4)


def _sums(x: Array, axis: Any) -> tuple[Array, Array]:
    """``(fl(sum x), fl(sum |x|))`` over ``axis`` in some order (any order is covered).

    Short single axes (the inner dimension of small matrix products) are summed by
    explicit slice additions, several times faster than ``np.sum`` there.
    """
    if isinstance(axis, (int, np.integer)) and 1 <= x.shape[axis] <= 16:
        v = np.moveaxis(x, axis, 0)
        s = v[0].copy()
        a = np.abs(v[0])
        for i in range(1, v.shape[0]):
            s += v[i]
            a += np.abs(v[i])
        return s, a
    return np.sum(x, axis=axis), np.sum(np.abs(x), axis=axis)


def sum_error_factor(n: int, rel: float) -> float:
    """``f`` of ``_sum_error``: ``|fl(sum x) - sum x| + rel sum |x| <= f fl(sum |x|)``."""
    g = sum_gamma(n)
    return g if rel == 0.0 else _float_up((gamma(max(n - 1, 0)) + rel) * (1.0 + g), 4)


def _sum_error(s_abs: Array, n: int, rel: float, abs_per_term: float) -> Array:
    """``>= |fl(sum x) - sum x| + rel sum |x| + n abs_per_term`` (see ``sum_down``)."""
    f = sum_error_factor(n, rel)
    err = up(s_abs * f)
    if abs_per_term:
        err = up(err + n * abs_per_term)
    return err


def _axis_count(shape: tuple[int, ...], axis: Any) -> int:
    if axis is None:
        return int(np.prod(shape, dtype=np.int64))
    axes = (axis,) if np.ndim(axis) == 0 else tuple(axis)
    return int(np.prod([shape[a] for a in axes], dtype=np.int64))


def sum_down(x: ArrayLike, axis: Any = None, *, rel: float = 0.0, abs_per_term: float = 0.0) -> Array:
    """Lower bound of the sum over ``axis`` of reals ``t_i >= x_i - rel |x_i| - abs_per_term``.

    With the defaults (``t_i = x_i``): a lower bound of the exact sum of ``x`` (Higham
    eq. 4.4, see the module docstring).  ``rel`` and ``abs_per_term`` let a caller fold
    the rounding error of the terms themselves into the sum's bound: a term computed by
    one rounded product satisfies this with ``rel = 2^-52``, ``abs_per_term = 2^-1074``
    (``|fl(p) - p| <= u |p| <= 2^-52 |fl(p)|`` plus half a subnormal spacing).  Proof:
    ``sum t >= fl(sum x) - (gamma_{n-1} + rel) sum |x| - n abs_per_term`` and
    ``sum |x| <= (1 + g) fl(sum |x|)`` with ``g = sum_gamma(n)``.
    """
    x = _f64(x)
    n = _axis_count(x.shape, axis)
    with np.errstate(invalid="ignore", over="ignore"):
        if n <= 1 and rel == 0.0 and abs_per_term == 0.0:
            return np.asarray(np.sum(x, axis=axis), dtype=np.float64)  # one term: exact
        s, s_abs = _sums(x, axis)
        return down(s - _sum_error(s_abs, n, rel, abs_per_term))


def sum_up(x: ArrayLike, axis: Any = None, *, rel: float = 0.0, abs_per_term: float = 0.0) -> Array:
    """Upper bound of the sum of reals ``t_i <= x_i + rel |x_i| + abs_per_term`` (see ``sum_down``)."""
    x = _f64(x)
    n = _axis_count(x.shape, axis)
    with np.errstate(invalid="ignore", over="ignore"):
        if n <= 1 and rel == 0.0 and abs_per_term == 0.0:
            return np.asarray(np.sum(x, axis=axis), dtype=np.float64)
        s, s_abs = _sums(x, axis)
        return up(s + _sum_error(s_abs, n, rel, abs_per_term))


# --------------------------------------------------------------------- compiled array forms
_DOWN1: Any = None
_UP1: Any = None
"""``down1`` / ``up1`` compiled (inlined into the flat loops), set by ``_compile_flat``."""


def _compile_flat() -> tuple[Any, Any]:
    """``down_raw`` / ``up_raw`` on flat float64 arrays as numba loops of ``down1`` / ``up1``.

    The loops read the compiled ``down1`` / ``up1`` as module globals, not as variables of
    this function's closure: numba's cache keys a closure's kernel by the pickled closure
    variables, and a pickled dispatcher carries a fresh id in every process, so a closure
    over one missed the cache and was compiled again (about 0.5 s) at every start."""
    global _DOWN1, _UP1
    try:
        import numba

        from smap_core import _kernel_cache  # noqa: F401  (before any kernel: the kernel cache's place, the CPU)
    except ImportError:  # pragma: no cover - numba is a dependency
        return None, None
    jit = numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
    _DOWN1 = numba.njit(fastmath=False, error_model="numpy", inline="always")(down1)
    _UP1 = numba.njit(fastmath=False, error_model="numpy", inline="always")(up1)

    @jit
    def down_flat(x, out):  # pragma: no cover - compiled
        for i in range(x.size):
            out[i] = _DOWN1(x[i])

    @jit
    def up_flat(x, out):  # pragma: no cover - compiled
        for i in range(x.size):
            out[i] = _UP1(x[i])

    return down_flat, up_flat


_DOWN_FLAT, _UP_FLAT = (None, None) if __import__("os").environ.get("SMAP_COMPILED", "1") == "0" else _compile_flat()
