"""Taylor-model matrix products, elementary functions and determinants.

Every function returns a Taylor model that encloses the exact result function on the
box whenever its arguments enclose theirs (Makino & Berz 2003), with the rounding of
every coefficient computation bounded into the remainder (see ``smap_core.arith.taylor``).

* :func:`matmul`: batched ``(..., m, k) @ (..., k, n)`` of Taylor models, float arrays
  and Intervals.  Model @ model gathers the monomial pairs of the two coefficient
  arrays and forms, per pair, one stacked float matrix product over the batch
  (``taylor_space.matmul_coeffs``; no Python loop over monomials or boxes); the
  truncated pairs, cross terms and rounding of the whole sum go into one remainder,
  bounded by nonnegative float matrix products rounded up.  Model @ float is one
  float matrix product per monomial.
* :func:`sincos`: ``sin`` and ``cos`` by the Taylor expansion around the constant
  coefficient ``c0``: ``f(c0 + h) = sum_{i<=k} f^(i)(c0) h^i / i! + R`` with
  ``|R| <= max|f^(k+1)| |h|^(k+1) / (k+1)!`` (Lagrange), the derivative values
  enclosed by ``Interval.sin``/``cos`` and ``max|f^(k+1)|`` bounded by the interval
  range of ``f^(k+1)`` over ``c0 + B(h)``; the input remainder ``I`` is added as
  ``|I|`` (sin and cos are 1-Lipschitz).  Fast path for affine arguments
  ``c + r x_j`` (one variable per element, e.g. a joint angle): the coefficients are
  ``f^(i)(c) r^i / i!`` directly, no model products.
* :func:`reciprocal`: ``1/(c0 + d) = (1/c0) sum_{i<=k} (-d/c0)^i + R``,
  ``|R| <= |d|^(k+1) / min|y|^(k+2)`` over the hull ``y`` of ``B(T)`` and ``c0``.
* :func:`det`: Laplace expansion along the rows with memoized minors over column
  subsets (division free): level ``r`` forms the ``C(d, r)`` minors of the first ``r``
  rows from those of level ``r - 1`` in one batched product; ``d 2^(d-1) - d``
  model products in total (186 for 6x6, 24564 for 12x12), ``d - 1`` vectorized levels;
  measured about 0.3-0.5 s for 1000 boxes at 6x6, ``n = 5``, order 3 (2 busy cores),
  1.4 s for 10 boxes at 12x12.
"""

from __future__ import annotations

import itertools
import math
from functools import lru_cache
from typing import Any, Literal

import numpy as np

from smap_core.arith import rounding as rnd
from smap_core.errors import SmapError
from smap_core.arith.interval import Interval
from smap_core.arith.taylor_space import (
    _lift,
    _summary,
    _widen,
    _matmul,
    matmul_coeffs,
    product_error,
    ub_add,
    ub_mag,
    ub_matmul,
    ub_mul,
)

TaylorModel = Any
"""A ``smap_core.arith.taylor.TaylorModel`` (not imported: ``taylor`` imports this module).
Results are built as the type of the model operand (``type(x)._make``)."""

ETA = rnd.ETA
_DET_CHUNK = 1 << 22
"""Coefficient elements per determinant level and chunk of boxes (memory bound)."""


# ----------------------------------------------------------------- matrix product
def _is_tm(x: Any) -> bool:
    """A Taylor model (it has a coefficient space); floats and Intervals have none."""
    return hasattr(x, "space") and hasattr(x, "coeffs")


def matmul(a: Any, b: Any) -> TaylorModel:
    """``a @ b`` for ``(..., m, k) @ (..., k, n)`` with at least one Taylor model."""
    if _is_tm(a) and _is_tm(b):
        return _matmul_tm(a, b)
    if _is_tm(a):
        if isinstance(b, Interval):
            return _matmul_tm(a, type(a).constant(a.space, b))
        return _matmul_float(a, np.asarray(b, dtype=np.float64), left=True)
    if _is_tm(b):
        if isinstance(a, Interval):
            return _matmul_tm(type(b).constant(b.space, a), b)
        return _matmul_float(b, np.asarray(a, dtype=np.float64), left=False)
    raise SmapError("taylor matmul: expected a TaylorModel operand")


def _check_mat(sa: tuple[int, ...], sb: tuple[int, ...]) -> None:
    if len(sa) < 2 or len(sb) < 2 or sa[-1] != sb[-2]:
        raise SmapError(f"TaylorModel @: expected shapes (..., m, k) @ (..., k, n), got {sa} @ {sb}")


def _matmul_tm(a: TaylorModel, b: TaylorModel) -> TaylorModel:
    if a.space is not b.space:
        raise SmapError(f"TaylorModel: cannot combine {a.space!r} with {b.space!r}")
    _check_mat(a.shape, b.shape)
    sp = a.space
    k = a.shape[-1]
    batch = np.broadcast_shapes(a.shape[:-2], b.shape[:-2])
    out_shape = batch + (a.shape[-2], b.shape[-1])
    P, m, n = sp.size, a.shape[-2], b.shape[-1]
    nb = math.prod(batch)
    ca = np.broadcast_to(_lift(a.coeffs, len(out_shape)), (P,) + batch + (m, k)).reshape(P, nb, m, k)
    cb = np.broadcast_to(_lift(b.coeffs, len(out_shape)), (P,) + batch + (k, n)).reshape(P, nb, k, n)
    acc = matmul_coeffs(sp, ca, cb)
    ma = ub_mag(a.rem.lo, a.rem.hi)
    mb = ub_mag(b.rem.lo, b.rem.hi)
    e = product_error(sp, _summary(a), _summary(b), ma, mb, inner=k)
    e = np.broadcast_to(e, out_shape)
    return type(a)._make(sp, acc.reshape((sp.size,) + out_shape), -e, e)


def _matmul_float(t: TaylorModel, f: Any, *, left: bool) -> TaylorModel:
    """``t @ f`` (``left``) or ``f @ t``, ``f`` a float array: one float product per monomial.

    Per coefficient the rounding error is at most ``gamma_k sum_l |t_l||f_l| + k eta``
    (Higham eq. 3.13); summed over the monomials that is ``gamma_k (|t|_1 @ |f|)``.
    The remainder is ``|I_t| @ |f|`` (symmetric).
    """
    sa, sb = (t.shape, f.shape) if left else (f.shape, t.shape)
    _check_mat(sa, sb)
    k = sa[-1]
    nd = max(t.ndim, f.ndim)
    tc = _lift(t.coeffs, nd)
    c = _matmul(tc, f) if left else np.matmul(f, tc)
    norm = _summary(t)[1]
    af = np.abs(f)
    mt = ub_mag(t.rem.lo, t.rem.hi)
    if left:
        rnd_err, rem = ub_matmul(norm, af), ub_matmul(mt, af)
    else:
        rnd_err, rem = ub_matmul(af, norm), ub_matmul(af, mt)
    e = ub_add(ub_add(ub_mul(rnd_err, rnd.gamma(k)), t.space.size * k * ETA), rem)
    e = np.broadcast_to(e, c.shape[1:])
    return type(t)._make(t.space, c, -e, e)


# ----------------------------------------------------------------- sin and cos
_FACT = [float(math.factorial(i)) for i in range(21)]


def _inv_fact_up(i: int) -> float:
    """An upper bound of ``1 / i!``."""
    return float(rnd.div_up(1.0, _FACT[i]))


def _deriv(s: Interval, c: Interval, func: str, i: int) -> tuple[Any, Any]:
    """Bounds of the ``i``-th derivative of sin/cos from bounds of sin and cos."""
    shift = i if func == "sin" else i + 1
    x = (s, c, -s, -c)[shift % 4]
    return x.lo, x.hi


def _derivative_mag(x_lo: Any, x_hi: Any, func: str, m: int) -> Any:
    """Bound of ``|f^(m)|`` over ``[x_lo, x_hi]`` for ``f`` = sin/cos (``<= 1``)."""
    box = Interval._make(x_lo, x_hi)
    use_sin = (m % 2 == 0) == (func == "sin")
    r = box.sin() if use_sin else box.cos()
    return np.minimum(r.mag(), 1.0)


def sincos(x: TaylorModel) -> tuple[TaylorModel, TaylorModel]:
    """Enclosures of ``(sin x, cos x)``; cached on ``x`` (robot code calls both)."""
    memo = x._memo
    if "sincos" not in memo:
        memo["sincos"] = _sincos(x)
    return memo["sincos"]


def _sincos(x: TaylorModel) -> tuple[TaylorModel, TaylorModel]:
    sp = x.space
    TM = type(x)  # results are built as the argument's type
    n, k, P = sp.nvars, sp.order, sp.size
    shape = x.shape
    flat = x.coeffs.reshape(P, -1)
    N = flat.shape[1]
    c0 = flat[0]
    pt = Interval._make(c0, c0)
    S0, C0 = pt.sin(), pt.cos()
    rin = ub_mag(x.rem.lo, x.rem.hi).reshape(-1)
    lin = flat[1 : n + 1]
    affine = not np.any(flat[n + 1 :]) and bool(np.all(np.count_nonzero(lin, axis=0) <= 1))
    if affine:
        j = np.argmax(np.abs(lin), axis=0) if n else np.zeros(N, dtype=np.int64)
        cols = np.arange(N)
        r = lin[j, cols] if n else np.zeros(N)
        bh = np.abs(r)
        rp = [np.ones(N)]  # r^i in floats
        ub = [np.ones(N)]  # upper bounds of |r|^i
        for _ in range(k + 1):
            rp.append(rp[-1] * r)
            ub.append(ub_mul(ub[-1], bh))
    else:
        h = TM._make(sp, np.concatenate([np.zeros((1, N)), flat[1:]]), np.zeros(N), np.zeros(N))
        bh_iv = h.bound()
        bh = ub_mag(bh_iv.lo, bh_iv.hi)
        powers = [h]
        for _ in range(k - 1):
            powers.append(powers[-1] * h)
        hk1 = bh
        for _ in range(k):
            hk1 = ub_mul(hk1, bh)
    xi_lo, xi_hi = rnd.sub_down(c0, bh), rnd.add_up(c0, bh)  # the Lagrange points
    out = []
    for func in ("sin", "cos"):
        dmax = _derivative_mag(xi_lo, xi_hi, func, k + 1)
        if affine:
            coeffs = np.zeros((P, N))
            err = ub_add(rin, ub_mul(ub_mul(ub[k + 1], dmax), _inv_fact_up(k + 1)))
            for i in range(k + 1):
                dlo, dhi = _deriv(S0, C0, func, i)
                mid = 0.5 * dlo + 0.5 * dhi
                rad = np.maximum(rnd.sub_up(dhi, mid), rnd.sub_up(mid, dlo))
                if i == 0 or n:
                    coeffs[sp.power_index[j, i] if n else 0, cols] = mid * rp[i] * (1.0 / _FACT[i])
                # |w - mid r^i / i!| <= gamma_{i+2} |mid| |r|^i / i! + (i + 2) eta; plus rad |r|^i / i!
                g = rnd.gamma(i + 2)
                term = ub_mul(ub_add(ub_mul(np.abs(mid), g), rad), ub_mul(ub[i], _inv_fact_up(i)))
                err = ub_add(err, ub_add(term, (i + 2) * ETA))
            out.append(TM._make(sp, coeffs.reshape((P,) + shape), -err.reshape(shape), err.reshape(shape)))
        else:
            dlo, dhi = _deriv(S0, C0, func, 0)
            m0, r0 = Interval._make(dlo, dhi).midrad()
            c = np.zeros((sp.size, N))
            c[0] = m0
            acc = TM._make(sp, c, np.broadcast_to(-r0, (N,)).copy(), np.broadcast_to(r0, (N,)).copy())
            for i in range(1, k + 1):
                dlo, dhi = _deriv(S0, C0, func, i)
                term = powers[i - 1] * Interval._make(rnd.div_down(dlo, _FACT[i]), rnd.div_up(dhi, _FACT[i]))
                acc = acc + term
            err = ub_add(rin, ub_mul(ub_mul(hk1, dmax), _inv_fact_up(k + 1)))
            lo, hi = _widen(acc.rem.lo, acc.rem.hi, err)
            out.append(TM._make(sp, acc.coeffs.reshape((P,) + shape), lo.reshape(shape), hi.reshape(shape)))
    return out[0], out[1]


# ----------------------------------------------------------------- reciprocal
def reciprocal(x: TaylorModel, *, on_zero: Literal["entire", "raise"] = "entire") -> TaylorModel:
    """Enclosure of ``1 / x`` where the range of ``x`` excludes 0.

    Where the hull of ``B(x)`` and the constant coefficient contains 0 the result is
    undefined: ``on_zero="entire"`` (default) returns zero coefficients and the
    remainder ``[-inf, inf]`` there (so any later bound of those elements is the whole
    line, a safe "unknown"), ``on_zero="raise"`` raises ``SmapError``.
    """
    sp = x.space
    k = sp.order
    b = x.bound()
    c0 = x.coeffs[0]
    ylo, yhi = np.minimum(b.lo, c0), np.maximum(b.hi, c0)
    bad = (ylo <= 0.0) & (yhi >= 0.0)
    if bad.any() and on_zero == "raise":
        raise SmapError(f"reciprocal: the divisor's range contains 0 in {int(bad.sum())} element(s)")
    c0s = np.where(bad, 1.0, c0)
    ilo, ihi = rnd.div_down(1.0, c0s), rnd.div_up(1.0, c0s)
    dco = x.coeffs.copy()
    dco[0] = 0.0  # d = x - c0, exactly (the remainder stays)
    d = type(x)._make(sp, dco, x.rem.lo, x.rem.hi)
    db = d.bound()
    dm = ub_mag(db.lo, db.hi)
    nw = -(d * Interval._make(ilo, ihi))  # -d / c0
    g = 1.0 + nw
    p = nw
    for _ in range(k - 1):
        p = p * nw
        g = g + p
    res = g * Interval._make(ilo, ihi)
    mig = np.where(bad, 1.0, np.where(ylo > 0.0, ylo, -yhi))
    num, den = dm, mig
    for _ in range(k):
        num = ub_mul(num, dm)
        den = rnd.mul_down(den, mig)
    den = np.maximum(rnd.mul_down(den, mig), 0.0)
    with np.errstate(divide="ignore"):
        R = rnd.div_up(num, den)  # den = 0 (underflow) gives inf
    lo, hi = _widen(res.rem.lo, res.rem.hi, R)
    coeffs = res.coeffs
    if bad.any():
        coeffs = np.where(bad, 0.0, coeffs)
        lo = np.where(bad, -np.inf, lo)
        hi = np.where(bad, np.inf, hi)
    return type(x)._make(sp, coeffs, lo, hi)


# ----------------------------------------------------------------- determinant
@lru_cache(maxsize=None)
def _det_tables(d: int) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]:
    """For each level ``r = 2..d``: column, sub-minor index and sign, shape ``(C(d, r), r)``.

    The minor of rows ``0..r-1`` and columns ``S`` (sorted) is
    ``sum_p (-1)^(r-1+p) a[r-1, S_p] minor(rows 0..r-2, S minus S_p)``.
    """
    levels = []
    prev = {s: i for i, s in enumerate(itertools.combinations(range(d), 1))}
    for r in range(2, d + 1):
        subsets = list(itertools.combinations(range(d), r))
        col = np.array(subsets, dtype=np.int64)
        sub = np.array([[prev[s[:p] + s[p + 1 :]] for p in range(r)] for s in subsets], dtype=np.int64)
        sign = np.array([[(-1.0) ** (r - 1 + p) for p in range(r)] for _ in subsets])
        levels.append((col, sub, sign))
        prev = {s: i for i, s in enumerate(subsets)}
    return tuple(levels)


def _signed(t: TaylorModel, sign: np.ndarray) -> TaylorModel:
    """``t * sign`` for ``sign`` in ``{-1, 1}`` (exact)."""
    pos = sign > 0
    return type(t)._make(
        t.space, t.coeffs * sign, np.where(pos, t.rem.lo, -t.rem.hi), np.where(pos, t.rem.hi, -t.rem.lo)
    )


def det(a: TaylorModel) -> TaylorModel:
    """Determinant of a square Taylor-model matrix of shape ``(..., d, d)``, ``d <= 12``.

    Division-free Laplace expansion with memoized minors (see the module docstring):
    ``d 2^(d-1) - d`` model products and ``d - 1`` vectorized levels.  The batch is
    processed in chunks so that one level holds at most about ``2^22`` coefficients.
    Returns a model of shape ``(...)``.
    """
    if a.ndim < 2 or a.shape[-1] != a.shape[-2]:
        raise SmapError(f"det: expected a square matrix of shape (..., d, d), got {a.shape}")
    d = a.shape[-1]
    if d > 12:
        raise SmapError(f"det: d = {d} > 12 is not supported (cost d 2^(d-1) model products)")
    batch = a.shape[:-2]
    nb = math.prod(batch)
    if d == 1:
        return a[..., 0, 0]
    flat = a.reshape((nb, d, d))
    per_box = a.space.size * math.comb(d, d // 2) * (d // 2 + 1)
    chunk = max(1, _DET_CHUNK // per_box)
    parts = [_det_flat(flat[s : s + chunk], d) for s in range(0, nb, chunk)]
    out = parts[0] if len(parts) == 1 else type(a)._concatenate(parts, axis=0)
    return out.reshape(batch)


def _det_flat(a: TaylorModel, d: int) -> TaylorModel:
    minors = a[:, 0, :]  # level 1: the entries of row 0, subsets {j}
    for r, (col, sub, sign) in zip(range(2, d + 1), _det_tables(d)):
        x = _signed(a[:, r - 1, col], sign)  # (nb, C, r)
        y = minors[:, sub]  # (nb, C, r)
        minors = _matmul_tm(x[:, :, None, :], y[:, :, :, None])[:, :, 0, 0]
    return minors[:, 0]

