"""Taylor models: polynomial plus interval remainder, vectorized over batches of boxes.

A :class:`TaylorModel` ``T = (p, I)`` of shape ``(*shape)`` holds, for every element, a
polynomial ``p`` of total degree ``<= order`` in ``n`` normalized variables
``x in [-1, 1]^n`` (coefficients ``coeffs`` of shape ``(P, *shape)``, monomial axis
first, monomials listed by :class:`~smap_core.arith.taylor_space.TMSpace`) and a remainder
interval ``I = rem`` of shape ``(*shape)`` (Berz & Hoffstaetter 1998; Makino & Berz
2003).  A box ``[lo, hi]`` of the search maps to ``q_j = c_j + r_j x_j`` (``c`` the
midpoint, ``r`` the radius, per box, so a batch of boxes is a batch of coefficient
arrays): see :func:`variables`.

Guarantee (the Taylor-model inclusion): if ``T`` encloses the function ``f`` on the
box, i.e. ``f(x) - p(x) in I`` for every ``x in [-1, 1]^n``, then every operation
returns a Taylor model that encloses the result function in the same sense, and
:meth:`TaylorModel.bound` returns an interval that contains ``f(x)`` for every ``x``.
The guarantee includes all floating-point rounding:

* the coefficients of a result are computed in round-to-nearest; their rounding error
  is bounded a priori (Higham's ``gamma_k`` bounds: ``|fl(a+b) - (a+b)| <= u|fl(a+b)|``
  per coefficient, ``gamma_M sum|a_i||b_j|`` for a coefficient that sums ``M``
  products, plus ``2^-1074`` per product for underflow) and, since ``|x^t| <= 1``,
  the sum over the monomials of these bounds is added to the remainder (as in the
  floating-point validation of Taylor-model arithmetic by Revol, Makino & Berz 2005);
* products drop the pairs with ``deg_i + deg_j > order`` and bound them by the
  degree sums ``sum |a_i| |b_j|``; the cross terms ``B(p_a) I_b + I_a B(p_b) + I_a I_b``
  use the magnitude bound ``|p| <= sum_t |c_t|`` (the product rule of Makino & Berz 2003);
* ``sin``, ``cos`` and ``reciprocal`` expand around the constant coefficient with
  rigorous enclosures of the derivative values and a Lagrange remainder;
* every bound is moved with ``smap_core.arith.rounding`` (``up``/``down``, at least one ulp)
  and the library sin/cos of the expansion point are enclosed by ``Interval.sin``/``cos``;
  an error sum of nonnegative terms may instead be evaluated whole in round-to-nearest
  and moved up once by ``taylor_space.ub_expr`` (``(1 - u)^-depth`` plus ``eta`` per
  product), and error bounds are floored at ``taylor_space.BOUND_FLOOR = 2^-300``
  (a larger bound, never subnormal: subnormal operands are slow).

Speed (the ``pa`` criteria's hot path, order 2): products of order <= 2 use explicit
formulas (``c_q = a_0 b_q + a_q b_0 + a_i b_j + a_j b_i``) in one numba pass that also
returns the degree sums of both operands and of the result (no separate pass for the
product's error bound); additions return the degree sums of the sum from the same pass.
The degree sums ("summary") of a result are memoized, and indexing, ``swapaxes``,
negation, products and sums with floats, ``_stack`` and ``_concatenate`` pass their
operands' summaries on (lazily) instead of recomputing them.  Without numba the same
formulas run in numpy.

Remainders stay finite unless an input is unbounded or a divisor may vanish
(``reciprocal`` then returns ``[-inf, inf]``); an infinite remainder propagates safely
(``0 * inf`` in a bound becomes ``inf``, never NaN, and ``bound`` maps NaN to the
infinite bound).

Layout: ``taylor_space`` (monomial tables, product kernel, nonnegative upper bounds),
this module (the type, arithmetic, indexing, ``bound``, :func:`variables`),
``taylor_ops`` (``@``, ``sin``/``cos``, ``reciprocal``, ``det``).

Conventions and limits: remainders of products, matrix products and functions are
symmetric intervals ``[-e, e]`` (the centre of an input remainder is not tracked
through a product); operands must share one ``TMSpace`` (``SmapError`` otherwise);
``bound`` is cheap (linear in ``P``) but not the exact range: mixed monomials such as
``x_i x_j`` are bounded by ``|c| [-1, 1]``, so on a single product of independent
intervals plain interval arithmetic can be tighter by ``O(r^2)``.

References: M. Berz and G. Hoffstaetter, "Computation and application of Taylor
polynomials with interval remainder bounds", Reliable Computing 4 (1998) 83-97;
K. Makino and M. Berz, "Taylor models and other validated functional inclusion
methods", Int. J. Pure Appl. Math. 4 (2003) 379-456; N. Revol, K. Makino, M. Berz,
"Taylor models and floating-point arithmetic: proof that arithmetic operations are
validated in COSY", J. Logic Algebraic Programming 64 (2005) 135-154; N. J. Higham,
*Accuracy and Stability of Numerical Algorithms*, 2nd ed. (2002), eqs. 3.8, 3.13, 4.4.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smap_core.arith import rounding as rnd
from smap_core.errors import SmapError
from smap_core.arith import taylor_ops
from smap_core.arith.interval import Interval
from smap_core.arith.taylor_space import (
    TMSpace,
    _lift,
    _summary,
    _widen,
    add_fused,
    fused_ok,
    mul_coeffs,
    mul_coeffs_low,
    mul_low_fused,
    product_error_raw,
    raw_summary,
    product_error,
    range_bound,
    summary,
    ub_add,
    rem_add_raw,
    ub_expr,
    ub_expr_raw,
    ub_mag,
    ub_mul,
    ub_sum,
    widen_raw,
)

__all__ = ["TMSpace", "TaylorModel", "variables"]

Array = NDArray[np.float64]
_U = rnd.U
_ETA = rnd.ETA
_FLOATS = (np.ndarray, np.generic, float, int)


_U1 = float(rnd.up(_U * (1.0 + 2.0 * _U)))  # >= u (1 + u)
"""``|fl(y) - y| <= u |fl(y)|`` and ``|fl(y)| <= (1 + u)|y|``: a product ``fl(a_t s)`` errs by at
most ``U1 |a_t s|`` (plus ``eta`` where it underflows)."""


def _has_summary(t: TaylorModel) -> bool:
    """Whether ``_summary(t)`` is available without a pass over the coefficients."""
    return "summary" in t._memo or "summary_fn" in t._memo


def _derive_summary(src: TaylorModel, dst: TaylorModel, fn: Any) -> TaylorModel:
    """Let ``dst`` bound its summary by ``fn(D, norm)`` of ``src``'s, lazily, if ``src`` has one."""
    if _has_summary(src):
        dst._memo["summary_fn"] = lambda: fn(*_summary(src))
    return dst


def _index_first(c: Array, index: Any) -> Array:
    """``c[:, *index]`` for an array whose first axis is not a value axis (numpy semantics
    of ``index`` on the value axes, separated advanced indices included)."""
    idx = index if isinstance(index, tuple) else (index,)
    adv = [p for p, i in enumerate(idx) if not (i is None or i is Ellipsis or isinstance(i, slice))]
    arrays = any(not isinstance(idx[p], (int, np.integer)) for p in adv)
    if not arrays or adv[-1] - adv[0] + 1 == len(adv):
        # basic, or adjacent advanced indices: numpy keeps their result axes in place
        return c[(slice(None),) + idx]
    # separated advanced indices move their axes first: index with the first axis last
    tail = (slice(None),) if any(i is Ellipsis for i in idx) else (Ellipsis, slice(None))
    return np.moveaxis(np.moveaxis(c, 0, -1)[idx + tail], -1, 0)


def _interval_midrad(x: Interval) -> tuple[Array, Array, Array]:
    """``m, dlo, dhi`` with ``[x.lo, x.hi] subset m + [dlo, dhi]``, ``m`` finite."""
    m = x.mid()
    return m, rnd.sub_down(x.lo, m), rnd.sub_up(x.hi, m)


@dataclass(frozen=True, eq=False)
class TaylorModel:
    """An array of Taylor models ``p(x) + I`` over ``x in [-1, 1]^nvars``.

    ``TaylorModel(coeffs, rem, space)`` validates the shapes; operations use the
    unchecked ``TaylorModel._make``.  Generic scalar type of ``smap_core.arith.algebra``.
    """

    coeffs: Array
    """Coefficients, float64, shape ``(P, *shape)``; ``P = space.size``, monomial axis first."""
    rem: Interval
    """Remainder interval, shape ``(*shape)``."""
    space: TMSpace
    """The shared monomial space ``TMSpace(nvars, order)``."""
    _memo: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    # numpy defers to us: ndarray op TaylorModel -> TaylorModel.__rop__
    __array_ufunc__ = None
    __array_priority__ = 2000

    def __post_init__(self) -> None:
        c = np.asarray(self.coeffs, dtype=np.float64)
        if not isinstance(self.space, TMSpace):
            raise SmapError("TaylorModel: space must be a TMSpace")
        if c.ndim < 1 or c.shape[0] != self.space.size:
            raise SmapError(
                f"TaylorModel: coeffs must have shape ({self.space.size}, *shape) for {self.space!r}, got {c.shape}"
            )
        if not isinstance(self.rem, Interval) or self.rem.shape != c.shape[1:]:
            raise SmapError(f"TaylorModel: rem must be an Interval of shape {c.shape[1:]}")
        if not np.isfinite(c).all():
            raise SmapError("TaylorModel: coefficients must be finite")
        object.__setattr__(self, "coeffs", c)

    @classmethod
    def _make(cls, space: TMSpace, coeffs: Array, lo: Array, hi: Array) -> TaylorModel:
        """Unchecked constructor (``lo``, ``hi``: remainder bounds of shape ``coeffs.shape[1:]``)."""
        obj = object.__new__(cls)
        object.__setattr__(obj, "coeffs", coeffs)
        object.__setattr__(obj, "rem", Interval._make(lo, hi))
        object.__setattr__(obj, "space", space)
        object.__setattr__(obj, "_memo", {})
        return obj

    # ------------------------------------------------------------- construction
    @classmethod
    def constant(cls, space: TMSpace, value: ArrayLike | Interval) -> TaylorModel:
        """The constant ``value`` (a float array, exact; or an Interval: midpoint plus remainder)."""
        if isinstance(value, Interval):
            m, dlo, dhi = _interval_midrad(value)
            return _const(space, m, np.shape(m), dlo, dhi)
        v = np.asarray(value, dtype=np.float64)
        return _const(space, v, v.shape)

    @classmethod
    def from_box(
        cls, space: TMSpace, lo: ArrayLike, hi: ArrayLike, *, var_axes: Sequence[int] | None = None
    ) -> TaylorModel:
        """Alias of :func:`variables`."""
        return variables(space, lo, hi, var_axes=var_axes)

    # ------------------------------------------------------------- array protocol
    @property
    def shape(self) -> tuple[int, ...]:
        return self.coeffs.shape[1:]

    @property
    def ndim(self) -> int:
        return self.coeffs.ndim - 1

    @property
    def nvars(self) -> int:
        return self.space.nvars

    @property
    def order(self) -> int:
        return self.space.order

    def __len__(self) -> int:
        return self.coeffs.shape[1]

    def __repr__(self) -> str:
        return f"TaylorModel(shape={self.shape}, nvars={self.nvars}, order={self.order})"

    def __getitem__(self, index: Any) -> TaylorModel:
        """Basic and integer-array indexing of the value axes (``Ellipsis`` and ``None`` too)."""
        c = _index_first(self.coeffs, index)
        out = TaylorModel._make(self.space, c, self.rem.lo[index], self.rem.hi[index])
        # The degree sums and norm of an element are those of the element: index them too.
        return _derive_summary(self, out, lambda D, norm: (_index_first(D, index), norm[index]))

    def swapaxes(self, axis1: int, axis2: int) -> TaylorModel:
        nd = self.ndim
        a1, a2 = axis1 % nd, axis2 % nd
        out = TaylorModel._make(
            self.space,
            np.swapaxes(self.coeffs, a1 + 1, a2 + 1),
            np.swapaxes(self.rem.lo, a1, a2),
            np.swapaxes(self.rem.hi, a1, a2),
        )
        return _derive_summary(
            self, out, lambda D, norm: (np.swapaxes(D, a1 + 1, a2 + 1), np.swapaxes(norm, a1, a2))
        )

    @property
    def mT(self) -> TaylorModel:  # noqa: N802 (numpy's name)
        """Transpose of the last two axes."""
        return self.swapaxes(-1, -2)

    def reshape(self, *shape: Any) -> TaylorModel:
        s = shape[0] if len(shape) == 1 and isinstance(shape[0], (tuple, list)) else shape
        lo = self.rem.lo.reshape(s)
        return TaylorModel._make(
            self.space, self.coeffs.reshape((self.space.size,) + lo.shape), lo, self.rem.hi.reshape(s)
        )

    def broadcast_to(self, shape: tuple[int, ...]) -> TaylorModel:
        shape = tuple(shape)
        c = np.broadcast_to(_lift(self.coeffs, len(shape)), (self.space.size,) + shape)
        return TaylorModel._make(
            self.space, c, np.broadcast_to(self.rem.lo, shape), np.broadcast_to(self.rem.hi, shape)
        )

    @classmethod
    def _stack(cls, items: Sequence[Any], axis: int = 0) -> TaylorModel:
        """``np.stack`` of Taylor models, float arrays and Intervals (broadcast to one shape).

        Written into one preallocated model: float items fill the constant coefficient
        only and broadcast items are never materialized (see :func:`_assemble`).
        """
        space = _space_of(items)
        parts = [x if isinstance(x, (TaylorModel, Interval)) else np.asarray(x, dtype=np.float64) for x in items]
        parts = [_as_tm(x, space) if isinstance(x, Interval) else x for x in parts]
        shape = np.broadcast_shapes(*(x.shape for x in parts))
        ax = axis % (len(shape) + 1)
        out_shape = shape[:ax] + (len(parts),) + shape[ax:]
        pre = (slice(None),) * ax
        return _assemble(space, parts, out_shape, [pre + (i,) for i in range(len(parts))])

    @classmethod
    def _concatenate(cls, items: Sequence[Any], axis: int = 0) -> TaylorModel:
        """``np.concatenate`` of Taylor models, float arrays and Intervals (one preallocated model)."""
        space = _space_of(items)
        parts = [x if isinstance(x, (TaylorModel, Interval)) else np.asarray(x, dtype=np.float64) for x in items]
        parts = [_as_tm(x, space) if isinstance(x, Interval) else x for x in parts]
        nd = parts[0].ndim
        if any(x.ndim != nd for x in parts) or nd == 0:
            raise SmapError("TaylorModel._concatenate: items must have one number of dimensions >= 1")
        ax = axis % nd
        rest = {x.shape[:ax] + x.shape[ax + 1 :] for x in parts}
        if len(rest) != 1:
            raise SmapError(f"TaylorModel._concatenate: shapes {[x.shape for x in parts]} differ off axis {axis}")
        sizes = [x.shape[ax] for x in parts]
        base = parts[0].shape
        out_shape = base[:ax] + (sum(sizes),) + base[ax + 1 :]
        pre = (slice(None),) * ax
        offsets = np.cumsum([0] + sizes)
        return _assemble(space, parts, out_shape, [pre + (slice(o, o + n),) for o, n in zip(offsets, sizes)])

    # ------------------------------------------------------------- arithmetic
    def __neg__(self) -> TaylorModel:
        """Exact."""
        out = TaylorModel._make(self.space, -self.coeffs, -self.rem.hi, -self.rem.lo)
        return _derive_summary(self, out, lambda D, norm: (D, norm))  # same magnitudes

    def __pos__(self) -> TaylorModel:
        return self

    def __add__(self, other: Any) -> TaylorModel:
        if isinstance(other, TaylorModel):
            return _add_tm(self, other)
        if isinstance(other, Interval):
            m, dlo, dhi = _interval_midrad(other)
            t = _add_float(self, m)
            lo, hi = rnd.add_down(t.rem.lo, dlo), rnd.add_up(t.rem.hi, dhi)
            return TaylorModel._make(self.space, t.coeffs, lo, hi)
        if isinstance(other, _FLOATS):
            return _add_float(self, np.asarray(other, dtype=np.float64))
        return NotImplemented

    __radd__ = __add__

    def __sub__(self, other: Any) -> TaylorModel:
        if isinstance(other, TaylorModel):
            return _add_tm(self, other, -1.0)
        if isinstance(other, Interval):
            return self + (-other)
        if isinstance(other, _FLOATS):
            return _add_float(self, -np.asarray(other, dtype=np.float64))
        return NotImplemented

    def __rsub__(self, other: Any) -> TaylorModel:
        return (-self) + other

    def __mul__(self, other: Any) -> TaylorModel:
        if isinstance(other, TaylorModel):
            return _mul_tm(self, other)
        if isinstance(other, Interval):
            return _mul_interval(self, other.lo, other.hi)
        if isinstance(other, _FLOATS):
            return _mul_float(self, np.asarray(other, dtype=np.float64))
        return NotImplemented

    __rmul__ = __mul__

    def __truediv__(self, other: Any) -> TaylorModel:
        """``self / other``; where ``0`` may be in the divisor, see :meth:`reciprocal`."""
        if isinstance(other, TaylorModel):
            return self * other.reciprocal()
        if isinstance(other, Interval):
            return _mul_interval(self, *_inv_interval(other.lo, other.hi))
        if isinstance(other, _FLOATS):
            s = np.asarray(other, dtype=np.float64)
            return _mul_interval(self, *_inv_interval(s, s))
        return NotImplemented

    def __rtruediv__(self, other: Any) -> TaylorModel:
        if isinstance(other, (Interval, *_FLOATS)):
            return self.reciprocal() * other
        return NotImplemented

    def __pow__(self, n: int) -> TaylorModel:
        """Integer power ``n >= 0`` by repeated squaring."""
        if not isinstance(n, (int, np.integer)) or n < 0:
            raise SmapError(f"TaylorModel.__pow__: expected an integer exponent >= 0, got {n!r}")
        result: TaylorModel | None = None
        base = self
        while True:
            if n & 1:
                result = base if result is None else result * base
            n >>= 1
            if not n:
                break
            base = base * base
        return result if result is not None else _const(self.space, np.ones(self.shape), self.shape)

    def __matmul__(self, other: Any) -> TaylorModel:
        if isinstance(other, (TaylorModel, Interval, *_FLOATS)):
            return taylor_ops.matmul(self, other)
        return NotImplemented

    def __rmatmul__(self, other: Any) -> TaylorModel:
        if isinstance(other, (Interval, *_FLOATS)):
            return taylor_ops.matmul(other, self)
        return NotImplemented

    def sum(self, axis: int = -1) -> TaylorModel:
        """Sum over one value axis; rounding error of the coefficient sums in the remainder."""
        ax = axis % self.ndim
        n = self.shape[ax]
        c = np.sum(self.coeffs, axis=ax + 1)
        err = ub_mul(ub_sum(np.sum(np.abs(self.coeffs), axis=ax + 1), axis=0), rnd.sum_gamma(n))
        lo = rnd.sub_down(rnd.sum_down(self.rem.lo, axis=ax), err)
        hi = rnd.add_up(rnd.sum_up(self.rem.hi, axis=ax), err)
        return TaylorModel._make(self.space, c, lo, hi)

    # ------------------------------------------------------------- functions
    def sin(self) -> TaylorModel:
        """Enclosure of ``sin`` of the model (see ``taylor_ops.sincos``)."""
        return taylor_ops.sincos(self)[0]

    def cos(self) -> TaylorModel:
        """Enclosure of ``cos`` of the model (see ``taylor_ops.sincos``)."""
        return taylor_ops.sincos(self)[1]

    def reciprocal(self, *, on_zero: Literal["entire", "raise"] = "entire") -> TaylorModel:
        """Enclosure of ``1 / self`` (see ``taylor_ops.reciprocal``)."""
        return taylor_ops.reciprocal(self, on_zero=on_zero)

    def det(self) -> TaylorModel:
        """Determinant of a square model matrix ``(..., d, d)`` (see ``taylor_ops.det``)."""
        return taylor_ops.det(self)

    def truncate(self, order: int) -> TaylorModel:
        """The same function in ``TMSpace(nvars, order)`` (``order <= self.order``).

        The dropped monomials (degree > ``order``) are bounded into the remainder with the
        range bound of :meth:`bound` (even monomials in ``[0, 1]``, others ``[-1, 1]``).
        """
        if order > self.order or order < 1:
            raise SmapError(f"truncate: expected 1 <= order <= {self.order}, got {order}")
        if order == self.order:
            return self
        sub = TMSpace(self.nvars, order)
        high = self.coeffs.copy()
        high[: sub.size] = 0.0
        b = TaylorModel._make(self.space, high, self.rem.lo, self.rem.hi).bound()
        return TaylorModel._make(sub, self.coeffs[: sub.size].copy(), b.lo, b.hi)

    def bound(self) -> Interval:
        """A range enclosure ``B(T)`` of the model over ``[-1, 1]^n``, remainder included.

        ``c_0 + sum_j range(a_j x_j + b_jj x_j^2) + sum_even a_t [0, 1] + sum_odd |a_t| [-1, 1]
        + I``: the univariate linear-plus-quadratic parts are bounded exactly (the vertex
        ``-a/(2b)`` is checked), monomials with all exponents even lie in ``[0, 1]``, the
        others in ``[-1, 1]`` (a refinement of the interval bound of Makino & Berz 2003; never wider than interval
        evaluation of the monomials).  Rounded outward; NaN becomes an infinite bound.
        """
        return Interval._make(*range_bound(self.space, self.coeffs, self.rem.lo, self.rem.hi))

    def mid_bound(self) -> tuple[Array, Array]:
        """``(mid, rad)`` of :meth:`bound`, a convenience for the criteria."""
        return self.bound().midrad()

    def evaluate(self, x: ArrayLike) -> Array:
        """The polynomial part at points ``x`` of shape ``(*shape, nvars)`` (float, not rigorous)."""
        x = np.asarray(x, dtype=np.float64)
        mono = np.prod(x[..., None, :] ** self.space.exponents, axis=-1)  # (..., P)
        return np.sum(np.moveaxis(mono, -1, 0) * self.coeffs, axis=0)


# ----------------------------------------------------------------- helpers


def _assemble(space: TMSpace, parts: list[Any], shape: tuple[int, ...], where: list[tuple[Any, ...]]) -> TaylorModel:
    """A model of ``shape`` whose region ``where[i]`` holds ``parts[i]`` (a Taylor model or a
    float array, exact: constant coefficient and zero remainder), by numpy assignment
    (which broadcasts).  If every model part has a summary, the result's is assembled the
    same way (floats: ``D_0 = |v|``), lazily; copying coefficients changes no bound."""
    P = space.size
    coeffs = np.empty((P,) + tuple(shape))
    lo = np.empty(shape)
    hi = np.empty(shape)
    for x, w in zip(parts, where):
        cw = (slice(None),) + w
        if isinstance(x, TaylorModel):
            coeffs[cw] = _lift(x.coeffs, lo[w].ndim)  # align the value axes, not the monomial axis
            lo[w] = x.rem.lo
            hi[w] = x.rem.hi
        else:
            coeffs[(0,) + w] = x
            coeffs[(slice(1, None),) + w] = 0.0
            lo[w] = 0.0
            hi[w] = 0.0
    out = TaylorModel._make(space, coeffs, lo, hi)
    if all(_has_summary(x) for x in parts if isinstance(x, TaylorModel)):

        def fn() -> tuple[Array, Array]:
            k = space.order
            D = np.empty((k + 1,) + tuple(shape))
            norm = np.empty(shape)
            for x, w in zip(parts, where):
                if isinstance(x, TaylorModel):
                    Dx, nx = _summary(x)
                    D[(slice(None),) + w] = _lift(Dx, norm[w].ndim)
                    norm[w] = nx
                else:
                    ax = np.abs(x)
                    D[(0,) + w] = ax
                    D[(slice(1, None),) + w] = 0.0
                    norm[w] = ax
            return D, norm

        out._memo["summary_fn"] = fn
    return out


def _const(
    space: TMSpace, value: Array, shape: tuple[int, ...], dlo: Any = 0.0, dhi: Any = 0.0
) -> TaylorModel:
    c = np.zeros((space.size,) + tuple(shape))
    c[0] = value
    lo = np.broadcast_to(np.asarray(dlo, dtype=np.float64), shape).copy()
    hi = np.broadcast_to(np.asarray(dhi, dtype=np.float64), shape).copy()
    return TaylorModel._make(space, c, lo, hi)


def _space_of(items: Sequence[Any]) -> TMSpace:
    spaces = {id(x.space): x.space for x in items if isinstance(x, TaylorModel)}
    if len(spaces) != 1:
        raise SmapError("TaylorModel: operands must share one TMSpace (same nvars and order)")
    return next(iter(spaces.values()))


def _as_tm(x: Any, space: TMSpace) -> TaylorModel:
    if isinstance(x, TaylorModel):
        if x.space is not space:
            raise SmapError(f"TaylorModel: cannot combine {x.space!r} with {space!r}")
        return x
    return TaylorModel.constant(space, x)


def _promote_all(items: Sequence[Any]) -> list[TaylorModel]:
    space = _space_of(items)
    tms = [_as_tm(x, space) for x in items]
    shape = np.broadcast_shapes(*(t.shape for t in tms))
    return [t if t.shape == shape else t.broadcast_to(shape) for t in tms]


def _check_space(a: TaylorModel, b: TaylorModel) -> None:
    if a.space is not b.space:
        raise SmapError(f"TaylorModel: cannot combine {a.space!r} with {b.space!r}")


def _add_tm(a: TaylorModel, b: TaylorModel, sign: float = 1.0) -> TaylorModel:
    """``a + b`` (``sign = 1``) or ``a - b`` (``sign = -1``, exact negation).

    The coefficients ``c_t = fl(a_t +- b_t)`` err by at most ``u |c_t|`` each (Higham eq.
    2.5; sums of subnormals are exact), so ``u sum_t |c_t|`` joins the remainder; the
    degree sums of ``c`` come out of the same pass and are kept for a later product.
    """
    _check_space(a, b)
    nd = max(a.ndim, b.ndim)
    shape = np.broadcast_shapes(a.shape, b.shape)
    ca, cb = _lift(a.coeffs, nd), _lift(b.coeffs, nd)
    sp = a.space
    raw = None
    if fused_ok(sp, shape):
        c, raw = add_fused(sp, ca, cb, shape, sign)
    else:
        c = ca + cb if sign > 0 else ca - cb
        S = summary(sp, c)
    with np.errstate(invalid="ignore", over="ignore"):
        if raw is not None:  # u sum_t |c_t| from the raw sum (P - 1 additions, one product)
            e = ub_expr_raw(raw[-1] * _U, sp.size, 1)
        else:
            e = ub_expr_raw(S[1] * _U, 1, 1)
        if sign > 0:
            lo, hi = rem_add_raw(a.rem.lo, a.rem.hi, b.rem.lo, b.rem.hi, e)
        else:
            lo, hi = rem_add_raw(a.rem.lo, a.rem.hi, -b.rem.hi, -b.rem.lo, e)
    res = TaylorModel._make(sp, c, lo, hi)
    if raw is None:
        res._memo["summary"] = S
    else:
        res._memo["summary_fn"] = lambda: raw_summary(sp, raw)
    return res


def _add_float(a: TaylorModel, s: Array) -> TaylorModel:
    shape = np.broadcast_shapes(a.shape, s.shape)
    c = np.array(np.broadcast_to(_lift(a.coeffs, len(shape)), (a.space.size,) + shape))
    c[0] += s
    e = ub_mul(np.abs(c[0]), _U)  # only the constant coefficient was rounded
    lo, hi = _widen(np.broadcast_to(a.rem.lo, shape), np.broadcast_to(a.rem.hi, shape), e)
    out = TaylorModel._make(a.space, c, lo, hi)
    if shape == a.shape:  # only D_0 = |c_0| changed
        c0 = c[0]

        def fn(D: Array, norm: Array) -> tuple[Array, Array]:
            D = D.copy()
            D[0] = np.abs(c0)
            return D, ub_sum(D, axis=0)

        _derive_summary(a, out, fn)
    return out


def _mul_float(a: TaylorModel, s: Array) -> TaylorModel:
    nd = max(a.ndim, s.ndim)
    c = _lift(a.coeffs, nd) * s
    P = a.space.size
    aS = np.abs(s)
    pos = s >= 0.0
    with np.errstate(invalid="ignore", over="ignore"):
        # Rounding of c: sum_t U1 |a_t s| + P eta <= norm |s| U1 + P eta, evaluated in round
        # to nearest and bounded by ub_expr (depth 3, two products).
        e = ub_expr_raw((_summary(a)[1] * aS) * _U1 + P * _ETA, 3, 2)
        lo = rnd.down_raw(np.multiply(np.where(pos, a.rem.lo, a.rem.hi), s))
        hi = rnd.up_raw(np.multiply(np.where(pos, a.rem.hi, a.rem.lo), s))
        lo, hi = widen_raw(lo, hi, e)
    out = TaylorModel._make(a.space, c, lo, hi)

    def fn(D: Array, norm: Array) -> tuple[Array, Array]:
        # |fl(a_t s)| <= |a_t| |s| (1 + u) + eta/2: D'_d <= (D_d |s| + P eta)(1 + gamma_4)
        return ub_expr(_lift(D, nd) * aS, 4, P + 1), ub_expr(norm * aS, 4, P + 1)

    return _derive_summary(a, out, fn)


def _mul_interval(a: TaylorModel, xlo: Array, xhi: Array) -> TaylorModel:
    """``a * [xlo, xhi]``: ``a * m + (p_a + I_a) * [dlo, dhi]`` with the midpoint ``m``."""
    m, dlo, dhi = _interval_midrad(Interval._make(xlo, xhi))
    t = _mul_float(a, m)
    norm = _summary(a)[1]
    extra = ub_mul(ub_add(norm, ub_mag(a.rem.lo, a.rem.hi)), ub_mag(dlo, dhi))
    lo, hi = _widen(t.rem.lo, t.rem.hi, extra)
    return TaylorModel._make(a.space, t.coeffs, lo, hi)


def _inv_interval(lo: Array, hi: Array) -> tuple[Array, Array]:
    """Bounds of ``1 / [lo, hi]``; ``[-inf, inf]`` where ``0`` is in ``[lo, hi]``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        zero = (lo <= 0.0) & (hi >= 0.0)
        ilo = np.where(zero, -np.inf, rnd.div_down(1.0, np.where(zero, 1.0, hi)))
        ihi = np.where(zero, np.inf, rnd.div_up(1.0, np.where(zero, 1.0, lo)))
    return ilo, ihi


def _mul_tm(a: TaylorModel, b: TaylorModel) -> TaylorModel:
    """Truncated product with rigorous remainder (Makino & Berz 2003)."""
    _check_space(a, b)
    sp = a.space
    shape = np.broadcast_shapes(a.shape, b.shape)
    nd = len(shape)
    ma = ub_mag(a.rem.lo, a.rem.hi)
    mb = ub_mag(b.rem.lo, b.rem.hi)
    if sp.order <= 2 and fused_ok(sp, shape):
        # One pass: coefficients and the degree sums of a, b (broadcast) and of the result.
        c, S = mul_low_fused(sp, _lift(a.coeffs, nd), _lift(b.coeffs, nd), shape)
        e = np.broadcast_to(product_error_raw(sp, S[0], S[1], ma, mb), shape)
        res = TaylorModel._make(sp, c, -e, e)
        res._memo["summary_fn"] = lambda: raw_summary(sp, S[2])
        return res
    if sp.order <= 2:
        c = mul_coeffs_low(sp, _lift(a.coeffs, nd), _lift(b.coeffs, nd))
    else:
        c = mul_coeffs(sp, _lift(a.coeffs, nd), _lift(b.coeffs, nd), shape)
    e = np.broadcast_to(product_error(sp, _summary(a), _summary(b), ma, mb, inner=1), shape)
    return TaylorModel._make(sp, c.reshape((sp.size,) + shape), -e, e)


def variables(
    space: TMSpace, lo: ArrayLike, hi: ArrayLike, *, var_axes: Sequence[int] | None = None
) -> TaylorModel:
    """Taylor models of the box coordinates: ``q_j = c_j + r_j x_v`` for a batch of boxes.

    ``lo``, ``hi``: shape ``(*batch, m)``, ``lo <= hi``.  ``var_axes`` lists the box
    coordinates that are Taylor variables, in variable order (coordinate ``var_axes[v]``
    becomes ``x_v``); default ``range(m)`` (requires ``m <= space.nvars``).  Returns a
    model of shape ``(*batch, m)`` whose element ``[..., j]`` is

    * for a variable: ``c_j + r_j x_v`` with ``c = (lo + hi)/2``, ``r = (hi - lo)/2`` in
      floats and their rounding error ``u(|c| + |r|) + 2 eta`` in the remainder, so that
      it encloses the exact affine map ``x -> lo + (hi - lo)(x + 1)/2`` (a degenerate
      box, ``lo == hi``, gives ``r = 0``);
    * for another coordinate: the constant ``lo`` when ``lo == hi``, else the midpoint
      plus the remainder ``[lo, hi] - mid`` (a plain interval, not a variable).
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    if lo.shape != hi.shape or lo.ndim < 1:
        raise SmapError(f"variables: lo and hi must have one shape (*batch, m), got {lo.shape} and {hi.shape}")
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()) or (lo > hi).any():
        raise SmapError("variables: expected finite bounds with lo <= hi")
    m = lo.shape[-1]
    axes = list(range(m)) if var_axes is None else [int(v) for v in var_axes]
    if len(axes) > space.nvars or len(set(axes)) != len(axes) or any(not 0 <= v < m for v in axes):
        raise SmapError(
            f"variables: var_axes must be at most {space.nvars} distinct coordinates in [0, {m}), got {axes}"
        )
    mid = 0.5 * lo + 0.5 * hi
    coeffs = np.zeros((space.size,) + lo.shape)
    coeffs[0] = mid
    rem_lo = rnd.sub_down(lo, mid)
    rem_hi = rnd.sub_up(hi, mid)
    point = lo == hi
    rem_lo[point] = 0.0
    rem_hi[point] = 0.0
    coeffs[0][point] = lo[point]
    if axes:
        ax = np.array(axes)
        r = 0.5 * hi[..., ax] - 0.5 * lo[..., ax]
        for v, j in enumerate(axes):
            coeffs[1 + v, ..., j] = r[..., v]
        e = ub_add(ub_mul(ub_add(np.abs(mid[..., ax]), np.abs(r)), _U), 2.0 * _ETA)
        rem_lo[..., ax] = -e
        rem_hi[..., ax] = e
        coeffs[0][..., ax] = mid[..., ax]
    return TaylorModel._make(space, coeffs, rem_lo, rem_hi)
