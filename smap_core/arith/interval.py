"""Interval arrays with rigorous outward rounding, vectorized over numpy arrays.

An ``Interval`` holds two float64 arrays ``lo`` and ``hi`` of the same shape; element
``i`` denotes the closed real interval ``[lo[i], hi[i]]`` (Moore's interval arithmetic,
the paper's Section II-C).  Infinite bounds are allowed (``[-inf, x]``, ``[x, inf]``,
``[-inf, inf]``); empty intervals are not representable.

Guarantee (the inclusion property): for every operation ``F`` implementing ``f``, and
all reals ``x_i`` in the argument intervals, ``f(x_1, ...)`` lies in
``F(X_1, ...)``, floating-point rounding included.  Arguments that are float arrays or
Python floats stand for the exact real they hold (a Python ``int`` beyond ``2^53`` is
widened to the floats around it).

Rounding: every bound computed by a floating-point operation is moved outward by
``smap_core.arith.rounding`` (``down`` / ``up``: at least one ulp, see that module's proof);
results of the library functions ``np.sin``, ``np.cos``, ``np.exp`` are widened by the
documented margin ``rounding.lib_down`` / ``lib_up``.  Bounds that are exact (negation,
``abs``, selection of existing endpoints, indexing) are not moved.  This module itself
never rounds.

Special cases (all documented in the methods):

* ``X / Y`` with ``0`` in ``Y`` gives the entire line ``[-inf, inf]`` in those elements
  (never a wrong finite interval).
* ``0 * inf`` corners are ignored in products (the other corners bound the product set);
  anything that still yields NaN becomes the trivial bound (``rounding.down`` maps NaN
  to ``-inf``, ``up`` to ``+inf``).
* ``sqrt`` is evaluated over ``X`` intersected with ``[0, inf)`` (its natural domain); an
  interval entirely below 0 raises ``ValueError``.
* ``sin``/``cos`` of an argument with ``|x| > rounding.SIN_COS_MAX_ARG`` (``2^20``) give
  ``[-1, 1]``.

Matrix products ``A @ B`` (batched, ``(..., m, k) @ (..., k, n)``) use the inf-sup
method by default: all ``m k n`` elementwise interval products, then an error-bounded
rounded sum over ``k`` (tightest).  ``matmul(A, B, method="midrad")`` uses Rump's
midpoint-radius product with a rigorous a-priori bound for the floating-point error
(three real matrix products, about 3x faster; radius overestimation at most a factor
1.5, Rump 1999, "Fast and parallel interval arithmetic", BIT 39; the bound assumes
classical matrix multiplication in any order, with or without FMA, as numpy/OpenBLAS).

Large arrays (more than 65536 elements) are evaluated in cache-sized slices along the
first axis; the kernels are elementwise (per batch index for products), so the result
is bit-identical to a one-shot evaluation, about twice as fast.

Compiled kernels: ``+``, ``-``, ``*``, ``/``, ``square``, ``sin`` and ``cos`` of operands
with at least ``COMPILED_MIN_SIZE`` elements (C-contiguous, writeable float64 arrays of
the result's shape, or scalars), and inf-sup matrix products of at least that many
scalar products (inner dimension 2 to 16), run in numba kernels (``smap_core.arith.interval_kernels``)
that perform the same floating-point operations as the numpy kernels below in one pass
per element: bit-identical results (the same rounding proofs), measured 3 to 10 times
faster for the arithmetic at 1e6 elements and about 1.8 times for sin/cos (whose two
library calls per element dominate).  Set ``COMPILED_MIN_SIZE`` to ``None`` (or the
environment variable ``SMAP_COMPILED=0`` before import) to use numpy everywhere.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smap_core.arith import rounding as rnd
from smap_core.arith.interval_endpoints import (
    _add_k,
    _corner_products,
    _div_k,
    _matmul_compiled_k,
    _matmul_midrad_k,
    _mul_k,
    _mul_point_k,
    _pow_nonneg,
    _square_k,
    _sub_k,
    _trig_k,
)
from smap_core.errors import SmapError

__all__ = [
    "Interval",
    "concatenate",
    "cos",
    "exp",
    "hull",
    "intersection",
    "matmul",
    "point",
    "sin",
    "sqrt",
    "square",
    "stack",
]

Array = NDArray[np.float64]

_TWO53 = 2.0**53

_SCALARS = (np.ndarray, np.generic, float, int, list, tuple)

COMPILED_MIN_SIZE: int | None = None if os.environ.get("SMAP_COMPILED", "1") == "0" else 4096
"""Operations on at least this many elements use the compiled kernels (None: never)."""


def _exact_bounds(x: Any) -> tuple[Array, Array] | None:
    """``(lo, hi)`` float64 arrays enclosing the exact value of a float-like ``x``.

    Returns None for types this module does not know (e.g. Taylor models), so that the
    binary operators can return NotImplemented.
    """
    if isinstance(x, Interval):
        return x.lo, x.hi
    if not isinstance(x, _SCALARS):
        return None
    if isinstance(x, bool):
        x = float(x)
    if isinstance(x, int) and not isinstance(x, np.generic):
        f = float(x)
        if abs(x) <= _TWO53:
            a = np.asarray(f)
            return a, a
        return rnd.next_down(f), rnd.next_up(f)
    arr = np.asarray(x)
    if arr.dtype.kind in "iu":
        f = arr.astype(np.float64)
        if arr.size and np.max(np.abs(f)) > _TWO53:
            return rnd.next_down(f), rnd.next_up(f)
        return f, f
    if arr.dtype.kind not in "fb":
        raise SmapError(f"Interval: cannot combine with an array of dtype {arr.dtype}")
    f = arr.astype(np.float64, copy=False)
    if np.isnan(f).any():
        raise SmapError("Interval: NaN in a float operand")
    if arr.dtype.itemsize > 8:  # long double: the conversion rounds
        return rnd.next_down(f), rnd.next_up(f)
    return f, f


def _foreign_type(items: Sequence[Any]) -> Any:
    """The type of the first item that is neither an Interval nor float-like, or None."""
    for i in items:
        if not isinstance(i, (Interval, *_SCALARS)):
            return type(i)
    return None


@dataclass(frozen=True, eq=False)
class Interval:
    """An array of closed real intervals ``[lo, hi]``.

    ``Interval(lo, hi)`` validates: ``lo`` and ``hi`` must have the same shape, contain
    no NaN, satisfy ``lo <= hi``, ``lo < inf`` and ``hi > -inf``; otherwise
    ``ValueError`` (``SmapError``).  ``Interval._make(lo, hi)`` skips the checks (for
    internal use on bounds known to be valid).
    """

    lo: Array
    """Lower bounds, float64, shape ``(*shape)``."""
    hi: Array
    """Upper bounds, float64, shape ``(*shape)``."""

    # numpy must not treat an Interval as an array: ndarray op Interval -> Interval.__rop__
    __array_ufunc__ = None
    __array_priority__ = 1000

    def __post_init__(self) -> None:
        lo = np.asarray(self.lo, dtype=np.float64)
        hi = np.asarray(self.hi, dtype=np.float64)
        if lo.shape != hi.shape:
            raise SmapError(
                f"Interval: lo has shape {lo.shape} but hi has shape {hi.shape}; "
                "expected equal shapes"
            )
        if np.isnan(lo).any() or np.isnan(hi).any():
            raise SmapError("Interval: NaN in bounds; expected real lo <= hi")
        bad = lo > hi
        if bad.any():
            i = tuple(int(j) for j in np.argwhere(bad)[0])
            raise SmapError(
                f"Interval: lower bound > upper bound at index {i} "
                f"(lo={float(lo[i])!r}, hi={float(hi[i])!r}); expected lo <= hi"
            )
        if (lo == np.inf).any() or (hi == -np.inf).any():
            raise SmapError("Interval: lo = +inf or hi = -inf (empty interval); expected lo < inf, hi > -inf")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    # ----------------------------------------------------------------- construction
    @classmethod
    def _make(cls, lo: ArrayLike, hi: ArrayLike) -> Interval:
        """Unchecked constructor: ``lo``, ``hi`` must be valid bounds of one shape."""
        obj = object.__new__(cls)
        object.__setattr__(obj, "lo", np.asarray(lo, dtype=np.float64))
        object.__setattr__(obj, "hi", np.asarray(hi, dtype=np.float64))
        return obj

    @classmethod
    def point(cls, x: ArrayLike) -> Interval:
        """The degenerate interval ``[x, x]`` (exact; NaN raises ``ValueError``)."""
        b = _exact_bounds(x)
        if b is None:
            raise SmapError(f"Interval.point: expected a float array, got {type(x).__name__}")
        return cls._make(b[0].copy(), b[1].copy())

    @classmethod
    def entire(cls, shape: tuple[int, ...] = ()) -> Interval:
        """``[-inf, inf]`` of the given shape."""
        return cls._make(np.full(shape, -np.inf), np.full(shape, np.inf))

    @classmethod
    def _coerce(cls, x: Any) -> Interval:
        """``x`` as an Interval (float arrays become point intervals)."""
        if isinstance(x, Interval):
            return x
        b = _exact_bounds(x)
        if b is None:
            raise SmapError(f"Interval: cannot convert {type(x).__name__}")
        return cls._make(*b)

    @classmethod
    def _stack(cls, items: Sequence[Any], axis: int = 0) -> Any:
        """``np.stack`` of Intervals and float arrays (floats become point intervals).

        If an item is of another generic type (a Taylor model), that type's ``_stack``
        handles the whole mix, so ``algebra.stack`` does not depend on the items' order.
        """
        other = _foreign_type(items)
        if other is not None:
            return other._stack(list(items), axis)
        ivs = [cls._coerce(i) for i in items]
        return cls._make(np.stack([i.lo for i in ivs], axis=axis), np.stack([i.hi for i in ivs], axis=axis))

    @classmethod
    def _concatenate(cls, items: Sequence[Any], axis: int = 0) -> Any:
        """``np.concatenate`` of Intervals and float arrays (another generic type: as ``_stack``)."""
        other = _foreign_type(items)
        if other is not None:
            return other._concatenate(list(items), axis)
        ivs = [cls._coerce(i) for i in items]
        return cls._make(
            np.concatenate([i.lo for i in ivs], axis=axis), np.concatenate([i.hi for i in ivs], axis=axis)
        )

    # ----------------------------------------------------------------- array protocol
    @property
    def shape(self) -> tuple[int, ...]:
        return self.lo.shape

    @property
    def ndim(self) -> int:
        return self.lo.ndim

    @property
    def size(self) -> int:
        return self.lo.size

    def __len__(self) -> int:
        return len(self.lo)

    def __getitem__(self, index: Any) -> Interval:
        """Basic and integer-array indexing, ``Ellipsis`` and ``None`` (exact)."""
        return Interval._make(self.lo[index], self.hi[index])

    def swapaxes(self, axis1: int, axis2: int) -> Interval:
        """``np.swapaxes`` of both bounds (exact)."""
        return Interval._make(np.swapaxes(self.lo, axis1, axis2), np.swapaxes(self.hi, axis1, axis2))

    def transpose(self, *axes: int) -> Interval:
        """``np.transpose`` (all axes reversed when no axes are given)."""
        ax: Any = axes or None
        if len(axes) == 1 and isinstance(axes[0], (tuple, list)):
            ax = tuple(axes[0])
        return Interval._make(np.transpose(self.lo, ax), np.transpose(self.hi, ax))

    @property
    def T(self) -> Interval:  # noqa: N802 (numpy's name)
        """All axes reversed, like ``ndarray.T``; see ``mT`` for batched matrices."""
        return self.transpose()

    @property
    def mT(self) -> Interval:  # noqa: N802 (numpy's name)
        """Transpose of the last two axes (a batched matrix transpose)."""
        return self.swapaxes(-1, -2)

    def reshape(self, *shape: Any) -> Interval:
        """``ndarray.reshape`` of both bounds (exact)."""
        return Interval._make(self.lo.reshape(*shape), self.hi.reshape(*shape))

    def broadcast_to(self, shape: tuple[int, ...]) -> Interval:
        """``np.broadcast_to`` of both bounds (exact, read-only views)."""
        return Interval._make(np.broadcast_to(self.lo, shape), np.broadcast_to(self.hi, shape))

    def copy(self) -> Interval:
        return Interval._make(self.lo.copy(), self.hi.copy())

    def __repr__(self) -> str:
        return f"Interval(lo={self.lo!r}, hi={self.hi!r})"

    # ----------------------------------------------------------------- measures
    def mid(self) -> Array:
        """A midpoint ``m`` in ``[lo, hi]`` (finite; 0 for ``[-inf, inf]``).

        Together with ``rad()``: ``[m - rad, m + rad]`` contains ``[lo, hi]`` (in reals).
        """
        with np.errstate(invalid="ignore", over="ignore"):
            m = 0.5 * self.lo + 0.5 * self.hi
        m = np.nan_to_num(m, nan=0.0, posinf=rnd.MAX, neginf=-rnd.MAX)
        return np.minimum(np.maximum(m, self.lo), self.hi)

    def rad(self) -> Array:
        """Radius rounded up: ``max(mid - lo, hi - mid)``, so ``[mid -+ rad]`` encloses."""
        m = self.mid()
        return self._rad_about(m)

    def _rad_about(self, m: Array) -> Array:
        with np.errstate(invalid="ignore", over="ignore"):
            return np.maximum(rnd.sub_up(m, self.lo), rnd.sub_up(self.hi, m))

    def midrad(self) -> tuple[Array, Array]:
        """``(mid, rad)`` with ``[mid - rad, mid + rad]`` containing the interval."""
        m = self.mid()
        return m, self._rad_about(m)

    def width(self) -> Array:
        """An upper bound of ``hi - lo``."""
        return rnd.sub_up(self.hi, self.lo)

    def mag(self) -> Array:
        """Magnitude ``max |x|`` over the interval (exact)."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def mig(self) -> Array:
        """Mignitude ``min |x|`` over the interval (exact; 0 if it contains 0)."""
        m = np.minimum(np.abs(self.lo), np.abs(self.hi))
        return np.where((self.lo <= 0.0) & (self.hi >= 0.0), 0.0, m)

    # ----------------------------------------------------------------- set operations
    def contains(self, x: ArrayLike) -> NDArray[np.bool_]:
        """``lo <= x <= hi`` elementwise, for float points ``x`` (broadcasting)."""
        x = np.asarray(x, dtype=np.float64)
        return (self.lo <= x) & (x <= self.hi)

    def contains_zero(self) -> NDArray[np.bool_]:
        return (self.lo <= 0.0) & (self.hi >= 0.0)

    def subset(self, other: Any) -> NDArray[np.bool_]:
        """``self`` is contained in ``other`` (elementwise)."""
        o = Interval._coerce(other)
        return (o.lo <= self.lo) & (self.hi <= o.hi)

    def interior(self, other: Any) -> NDArray[np.bool_]:
        """``self`` lies in the interior of ``other`` (elementwise)."""
        o = Interval._coerce(other)
        return (o.lo < self.lo) & (self.hi < o.hi)

    def intersects(self, other: Any) -> NDArray[np.bool_]:
        o = Interval._coerce(other)
        return (self.lo <= o.hi) & (o.lo <= self.hi)

    def hull(self, other: Any) -> Interval:
        """Smallest interval containing both (exact)."""
        o = Interval._coerce(other)
        return Interval._make(np.minimum(self.lo, o.lo), np.maximum(self.hi, o.hi))

    def intersection(self, other: Any) -> Interval:
        """Intersection (exact); raises ``ValueError`` if it is empty anywhere (see ``intersects``)."""
        o = Interval._coerce(other)
        lo = np.maximum(self.lo, o.lo)
        hi = np.minimum(self.hi, o.hi)
        if (lo > hi).any():
            raise SmapError("Interval.intersection: empty intersection; check intersects() first")
        return Interval._make(lo, hi)

    def is_point(self) -> NDArray[np.bool_]:
        return self.lo == self.hi

    def maximum(self, other: Any) -> Interval:
        """Elementwise ``max(x, y)`` range (exact)."""
        o = Interval._coerce(other)
        return Interval._make(np.maximum(self.lo, o.lo), np.maximum(self.hi, o.hi))

    def minimum(self, other: Any) -> Interval:
        """Elementwise ``min(x, y)`` range (exact)."""
        o = Interval._coerce(other)
        return Interval._make(np.minimum(self.lo, o.lo), np.minimum(self.hi, o.hi))

    # ----------------------------------------------------------------- arithmetic
    def __neg__(self) -> Interval:
        """``-X = [-hi, -lo]`` (exact)."""
        return Interval._make(-self.hi, -self.lo)

    def __pos__(self) -> Interval:
        return self

    def __add__(self, other: Any) -> Interval:
        """``X + Y``: ``[down(lo_x + lo_y), up(hi_x + hi_y)]``."""
        b = _exact_bounds(other)
        if b is None:
            return NotImplemented
        return _elementwise(_add_k, self.lo, self.hi, b[0], b[1])

    __radd__ = __add__

    def __sub__(self, other: Any) -> Interval:
        """``X - Y``: ``[down(lo_x - hi_y), up(hi_x - lo_y)]``."""
        b = _exact_bounds(other)
        if b is None:
            return NotImplemented
        return _elementwise(_sub_k, self.lo, self.hi, b[0], b[1])

    def __rsub__(self, other: Any) -> Interval:
        """``y - X``: ``[down(lo_y - hi_x), up(hi_y - lo_x)]`` (Moore 1966)."""
        b = _exact_bounds(other)
        if b is None:
            return NotImplemented
        return _elementwise(_sub_k, b[0], b[1], self.lo, self.hi)

    def __mul__(self, other: Any) -> Interval:
        """``X * Y``: hull of the four endpoint products, rounded outward (Moore 1966).

        ``0 * inf`` corners (NaN) are ignored by ``fmin``/``fmax``: the remaining corners
        already bound the product set; if all four are NaN the bound becomes infinite.
        """
        b = _exact_bounds(other)
        if b is None:
            return NotImplemented
        if b[0] is b[1]:
            # an exact real (a float, or an int of at most 2^53): two corners suffice; an
            # int beyond 2^53 is the interval between its neighbouring floats (4 corners)
            return _mul_point(self.lo, self.hi, b[0])
        return _mul(self.lo, self.hi, b[0], b[1])

    __rmul__ = __mul__

    def __truediv__(self, other: Any) -> Interval:
        """``X / Y``; elements where ``0`` is in ``Y`` give ``[-inf, inf]``."""
        b = _exact_bounds(other)
        if b is None:
            return NotImplemented
        return _elementwise(_div_k, self.lo, self.hi, b[0], b[1])

    def __rtruediv__(self, other: Any) -> Interval:
        """``y / X``; elements where ``0`` is in ``X`` give ``[-inf, inf]``."""
        b = _exact_bounds(other)
        if b is None:
            return NotImplemented
        return _elementwise(_div_k, b[0], b[1], self.lo, self.hi)

    def __pow__(self, n: Any) -> Interval:
        """``X ** n`` for integer ``n`` (tight: even powers use mig/mag).

        ``n = 0`` gives ``[1, 1]``; negative ``n`` is ``1 / X**|n|`` (entire line where
        0 is in X).  Non-integer exponents raise ``ValueError``.
        """
        if isinstance(n, (float, np.floating)) and float(n).is_integer():
            n = int(n)
        if not isinstance(n, (int, np.integer)) or isinstance(n, bool):
            raise SmapError(f"Interval.__pow__: expected an integer exponent, got {n!r}")
        n = int(n)
        if n == 0:
            return Interval._make(np.ones(self.shape), np.ones(self.shape))
        if n < 0:
            return 1.0 / (self**-n)
        if n == 1:
            return self
        if n % 2 == 0:
            return Interval._make(_pow_nonneg(self.mig(), n, rnd.down), _pow_nonneg(self.mag(), n, rnd.up))
        # odd: monotone increasing, x^n = sign(x) |x|^n
        lo_abs = np.abs(self.lo)
        hi_abs = np.abs(self.hi)
        lo = np.where(self.lo >= 0.0, _pow_nonneg(lo_abs, n, rnd.down), -_pow_nonneg(lo_abs, n, rnd.up))
        hi = np.where(self.hi >= 0.0, _pow_nonneg(hi_abs, n, rnd.up), -_pow_nonneg(hi_abs, n, rnd.down))
        return Interval._make(lo, hi)

    def square(self) -> Interval:
        """``X^2`` tight: ``[mig^2, mag^2]`` rounded outward (``[-1, 2]^2 = [0, 4]``)."""
        return _elementwise(_square_k, self.lo, self.hi)

    def __abs__(self) -> Interval:
        """``|X| = [mig, mag]`` (exact)."""
        return Interval._make(self.mig(), self.mag())

    def abs(self) -> Interval:
        """``|X|``, see ``__abs__``."""
        return self.__abs__()

    def sqrt(self) -> Interval:
        """``sqrt`` over ``X`` intersected with ``[0, inf)`` (IEEE sqrt is correctly rounded).

        Raises ``ValueError`` if some element lies entirely below 0.
        """
        if (self.hi < 0.0).any():
            raise SmapError("Interval.sqrt: interval entirely below 0; expected hi >= 0")
        return Interval._make(rnd.sqrt_down(np.maximum(self.lo, 0.0)), rnd.sqrt_up(self.hi))

    def exp(self) -> Interval:
        """``exp`` (monotone): library values widened by ``rounding.lib_down``/``lib_up``."""
        with np.errstate(over="ignore", invalid="ignore"):
            lo = np.maximum(rnd.lib_down(np.exp(self.lo), rnd.LIB_ABS_EXP), 0.0)
            hi = rnd.lib_up(np.exp(self.hi), rnd.LIB_ABS_EXP)
        return Interval._make(lo, hi)

    def cos(self) -> Interval:
        """Tight enclosure of the range of cos over ``X`` (any width).

        The maxima ``2j pi`` and minima ``(2j+1) pi`` inside ``X`` are detected from
        rigorous bounds of ``lo / pi`` and ``hi / pi``: every integer ``j`` with
        ``j pi`` in ``X`` lies in ``[ceil(L), floor(H)]``, ``L <= lo/pi``, ``H >= hi/pi``
        (a critical point may be reported that is not there, which only widens).
        Otherwise cos is monotone on ``X`` and the endpoint values (widened by the
        library margin) bound it.  ``|x| > 2^20`` gives ``[-1, 1]``.
        """
        return _elementwise(_trig_k, self.lo, self.hi, 0.0)

    def sin(self) -> Interval:
        """Tight enclosure of the range of sin over ``X``: as ``cos``, with critical points
        ``pi/2 + j pi`` (maxima for even ``j``).
        """
        return _elementwise(_trig_k, self.lo, self.hi, 0.5)

    # ----------------------------------------------------------------- reductions
    def sum(self, axis: Any = None) -> Interval:
        """Sum over ``axis``: error-bounded (``rounding.sum_down`` / ``sum_up``, Higham eq. 4.4)."""
        return Interval._make(rnd.sum_down(self.lo, axis=axis), rnd.sum_up(self.hi, axis=axis))

    def prod(self, axis: int | None = None) -> Interval:
        """Product over ``axis`` by successive interval multiplications (loop over the axis)."""
        if axis is None:
            x = self.reshape(-1)
        else:
            x = Interval._make(np.moveaxis(self.lo, axis, 0), np.moveaxis(self.hi, axis, 0))
        if x.shape[0] == 0:
            return Interval._make(np.ones(x.shape[1:]), np.ones(x.shape[1:]))
        acc = x[0]
        for i in range(1, x.shape[0]):
            acc = acc * x[i]
        return acc

    # ----------------------------------------------------------------- matrix product
    def __matmul__(self, other: Any) -> Interval:
        """``X @ Y``: ``matmul(X, Y)`` (inf-sup; encloses every member product)."""
        if _exact_bounds(other) is None:
            return NotImplemented
        return matmul(self, other)

    def __rmatmul__(self, other: Any) -> Interval:
        """``F @ X`` for a float array ``F``: ``matmul(F, X)``."""
        if _exact_bounds(other) is None:
            return NotImplemented
        return matmul(other, self)


# --------------------------------------------------------------------- kernels
# Each kernel maps float64 bound arrays to a pair (lo, hi); ``_elementwise`` runs it on
# cache-sized slices of large arrays (about twice as fast at 1e6 elements: the
# temporaries stay in cache and are not freshly mapped pages).
_CHUNK = 1 << 14


def _elementwise(kernel: Any, *args: Any) -> Interval:
    """``Interval(*kernel(*args))``, evaluated in slices along axis 0 when large.

    The kernels are elementwise, so slicing does not change any result bit.  One
    ``np.errstate`` covers the whole operation (the kernels use ``rounding.down_raw``).
    """
    shapes = [np.shape(a) for a in args]
    shape = shapes[0]
    if any(sh != shape for sh in shapes):
        shape = np.broadcast_shapes(*shapes)
    size = math.prod(shape)
    if COMPILED_MIN_SIZE is not None and size >= COMPILED_MIN_SIZE:
        r = _compiled(kernel, args, shape)
        if r is not None:
            return Interval._make(*r)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        if size <= 4 * _CHUNK or len(shape) == 0:
            return Interval._make(*kernel(*args))
        rows = max(1, _CHUNK * shape[0] // size)
        if rows * 2 > shape[0]:
            return Interval._make(*kernel(*args))
        nd = len(shape)
        padded = [np.reshape(a, (1,) * (nd - len(sh)) + sh) if isinstance(a, np.ndarray) else a
                  for a, sh in zip(args, shapes)]
        lo = np.empty(shape)
        hi = np.empty(shape)
        for s in range(0, shape[0], rows):
            e = min(s + rows, shape[0])
            part = [a[s:e] if isinstance(a, np.ndarray) and a.ndim == nd and a.shape[0] != 1 else a
                    for a in padded]
            lo[s:e], hi[s:e] = kernel(*part)
    return Interval._make(lo, hi)


def _compiled(kernel: Any, args: tuple[Any, ...], shape: tuple[int, ...]) -> tuple[Array, Array] | None:
    """The compiled counterpart of ``kernel(*args)`` (``smap_core.arith.interval_kernels``), or
    None where it does not apply (other operand layouts; numba missing)."""
    global COMPILED_MIN_SIZE
    try:
        from smap_core.arith import interval_kernels as ik
    except ImportError:  # pragma: no cover - numba is a dependency
        COMPILED_MIN_SIZE = None
        return None
    if kernel is _mul_k:
        return ik.binary("mul", *args, shape)
    if kernel is _add_k:
        return ik.binary("add", *args, shape)
    if kernel is _sub_k:
        return ik.binary("sub", *args, shape)
    if kernel is _div_k:
        return ik.binary("div", *args, shape)
    if kernel is _mul_point_k:
        return ik.mul_point(*args, shape)
    if kernel is _trig_k:
        return ik.trig(*args, shape)
    if kernel is _square_k:
        return ik.square(*args, shape)
    return None


def _mul(alo: Array, ahi: Array, blo: Array, bhi: Array) -> Interval:
    return _elementwise(_mul_k, alo, ahi, blo, bhi)


def _mul_point(alo: Array, ahi: Array, c: Array) -> Interval:
    return _elementwise(_mul_point_k, alo, ahi, c)


def _as_matrix_operands(a: Any, b: Any) -> tuple[Any, Any, bool, bool]:
    """Promote 1-D operands like ``np.matmul`` (returns flags for squeezing)."""
    sq_a = np.ndim(a.lo if isinstance(a, Interval) else a) == 1
    sq_b = np.ndim(b.lo if isinstance(b, Interval) else b) == 1
    if sq_a:
        a = a[None, :] if isinstance(a, Interval) else np.asarray(a)[None, :]
    if sq_b:
        b = b[:, None] if isinstance(b, Interval) else np.asarray(b)[:, None]
    return a, b, sq_a, sq_b


def _matmul_shape_check(sa: tuple[int, ...], sb: tuple[int, ...]) -> None:
    if len(sa) < 2 or len(sb) < 2 or sa[-1] != sb[-2]:
        raise SmapError(
            f"matmul: shapes {sa} and {sb} do not match; expected (..., m, k) @ (..., k, n)"
        )


def matmul(a: Any, b: Any, *, method: Literal["infsup", "midrad"] = "infsup") -> Interval:
    """Batched matrix product ``(..., m, k) @ (..., k, n)`` of Intervals and float arrays.

    Inclusion: contains ``A B`` for every member ``A`` of ``a`` and ``B`` of ``b``.

    * ``"infsup"`` (default, tightest): the ``m k n`` elementwise interval products,
      then ``Interval.sum`` over ``k`` (error-bounded sum, Higham eq. 4.4).
    * ``"midrad"``: Rump's midpoint-radius product (BIT 39, 1999, eq. for ``<A> * <B>``):
      ``mid = fl(Am Bm)``, ``rad >= |Am| Br + Ar (|Bm| + Br) + gamma_k |Am| |Bm|``, the
      last term bounding the error of ``fl(Am Bm)`` in any summation order (Higham eq.
      3.13); every real product is inflated by ``1 + rounding.matmul_gamma(k)`` and
      ``k 2^-1074`` per product for underflow.
    """
    a, b, sq_a, sq_b = _as_matrix_operands(a, b)
    sa = a.shape if isinstance(a, Interval) else np.shape(a)
    sb = b.shape if isinstance(b, Interval) else np.shape(b)
    _matmul_shape_check(sa, sb)
    if method == "infsup":
        out = _matmul_chunked(_matmul_infsup, a, b, sa, sb)
    elif method == "midrad":
        out = _matmul_chunked(_matmul_midrad, a, b, sa, sb)
    else:
        raise SmapError(f"matmul: unknown method {method!r}; expected 'infsup' or 'midrad'")
    if sq_a:
        out = out[..., 0, :]
    if sq_b:
        out = out[..., 0]
    return out


def _matmul_chunked(fn: Any, a: Any, b: Any, sa: tuple[int, ...], sb: tuple[int, ...]) -> Interval:
    """``fn(a, b)`` over slices of the (flattened, broadcast) batch when the work is large.

    Every output entry depends only on its own batch index, so slicing changes no bit.
    """
    m, k = sa[-2:]
    n = sb[-1]
    batch = np.broadcast_shapes(sa[:-2], sb[:-2])
    nb = int(np.prod(batch, dtype=np.int64))
    per = max(1, m * k * n)
    if nb * per <= 4 * _CHUNK or nb < 2:
        return fn(a, b)

    def flat(x: Any, s: tuple[int, ...]) -> Any:
        if len(s) == 2:
            return x  # no batch axes: shared by every slice
        if isinstance(x, Interval):
            return Interval._make(np.broadcast_to(x.lo, (*batch, *s[-2:])).reshape(-1, *s[-2:]),
                                  np.broadcast_to(x.hi, (*batch, *s[-2:])).reshape(-1, *s[-2:]))
        return np.broadcast_to(np.asarray(x, dtype=np.float64), (*batch, *s[-2:])).reshape(-1, *s[-2:])

    fa, fb = flat(a, sa), flat(b, sb)
    rows = max(1, _CHUNK // per)
    lo = np.empty((nb, m, n))
    hi = np.empty((nb, m, n))
    for s in range(0, nb, rows):
        e = min(s + rows, nb)
        r = fn(fa[s:e] if len(sa) > 2 else fa, fb[s:e] if len(sb) > 2 else fb)
        lo[s:e] = r.lo
        hi[s:e] = r.hi
    return Interval._make(lo.reshape(*batch, m, n), hi.reshape(*batch, m, n))


def _matmul_infsup(a: Any, b: Any) -> Interval:
    """Sum over k of the elementwise interval products; the products' own rounding error
    (``<= 2^-52 |fl(p)| + 2^-1074`` each, monotone in the corner, so it holds for the
    min/max corner) is folded into the error-bounded sum (``rounding.sum_down``)."""
    a_iv = isinstance(a, Interval)
    b_iv = isinstance(b, Interval)
    r = _matmul_compiled(a, b, a_iv, b_iv)
    if r is not None:
        return r
    if a_iv and b_iv:
        lo, hi = _corner_products(a.lo[..., :, :, None], a.hi[..., :, :, None],
                                  b.lo[..., None, :, :], b.hi[..., None, :, :])
    elif a_iv:
        bl, _ = _exact_bounds(b)  # type: ignore[misc]
        lo, hi = _corner_products(a.lo[..., :, :, None], a.hi[..., :, :, None], bl[..., None, :, :], None)
    else:
        al, _ = _exact_bounds(a)  # type: ignore[misc]
        lo, hi = _corner_products(b.lo[..., None, :, :], b.hi[..., None, :, :], al[..., :, :, None], None)
    rel, eta = rnd.EPS, rnd.ETA
    return Interval._make(rnd.sum_down(lo, axis=-2, rel=rel, abs_per_term=eta),
                          rnd.sum_up(hi, axis=-2, rel=rel, abs_per_term=eta))


def _matmul_compiled(a: Any, b: Any, a_iv: bool, b_iv: bool) -> Interval | None:
    """``_matmul_infsup`` by the compiled kernels, bit for bit, or None where they do not
    apply (see ``interval_endpoints._matmul_compiled_k``)."""
    if COMPILED_MIN_SIZE is None:
        return None
    r = _matmul_compiled_k((a.lo, a.hi) if a_iv else a, (b.lo, b.hi) if b_iv else b, COMPILED_MIN_SIZE)
    return None if r is None else Interval._make(*r)


def _matmul_midrad(a: Any, b: Any) -> Interval:
    """Rump's midpoint-radius product with the a-priori error bound (see ``matmul``)."""
    A = Interval._coerce(a)
    B = Interval._coerce(b)
    return Interval._make(*_matmul_midrad_k(*A.midrad(), *B.midrad()))


# --------------------------------------------------------------------- module-level functions
def point(x: ArrayLike) -> Interval:
    """``[x, x]``; see ``Interval.point``."""
    return Interval.point(x)


def sin(x: Any) -> Any:
    """``Interval.sin`` for Intervals, ``np.sin`` for floats."""
    return x.sin() if isinstance(x, Interval) else np.sin(x)


def cos(x: Any) -> Any:
    """``Interval.cos`` for Intervals, ``np.cos`` for floats."""
    return x.cos() if isinstance(x, Interval) else np.cos(x)


def sqrt(x: Any) -> Interval:
    """``Interval.sqrt`` (floats become point intervals)."""
    return Interval._coerce(x).sqrt()


def exp(x: Any) -> Interval:
    """``Interval.exp`` (floats become point intervals)."""
    return Interval._coerce(x).exp()


def square(x: Any) -> Interval:
    """``Interval.square`` (floats become point intervals)."""
    return Interval._coerce(x).square()


def hull(a: Any, b: Any) -> Interval:
    """``Interval.hull``."""
    return Interval._coerce(a).hull(b)


def intersection(a: Any, b: Any) -> Interval:
    """``Interval.intersection``."""
    return Interval._coerce(a).intersection(b)


def stack(items: Sequence[Any], axis: int = 0) -> Interval:
    """``Interval._stack``."""
    return Interval._stack(items, axis)


def concatenate(items: Sequence[Any], axis: int = 0) -> Interval:
    """``Interval._concatenate``."""
    return Interval._concatenate(items, axis)
