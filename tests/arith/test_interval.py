"""Property tests of smap_core.arith.interval: containment f(x) in F(X) against high precision.

Oracle: python-flint ``arb`` balls at 200 bits (rigorous; a comparison counts only when
arb proves it), cross-checked against mpmath at 60 digits on a subsample.  Each
hypothesis example draws random intervals of one *regime* (unit, straddling 0,
degenerate, huge, tiny, mixed magnitudes, wide / several periods) and many random
points inside (endpoints included), so each operation sees >= 100,000 containment
cases in the default run (set ``SMAP_CASE_REPORT=path.json`` to write the counts);
``-m slow`` runs a sweep ten times larger.

Arrays of at least ``interval.COMPILED_MIN_SIZE`` elements run in the compiled kernels
(``smap_core.arith.interval_kernels``); the tests at the end check them bit for bit against
the numpy kernels (edge cases mixed in) and for containment against arb on their own.
"""

from __future__ import annotations

import math
import zlib
from collections import Counter
from collections.abc import Callable
from fractions import Fraction
from typing import Any

import flint
import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from conftest import write_case_report
from hypothesis import strategies as st

from smap_core.arith import algebra
from smap_core.arith import interval as iv
from smap_core.arith import rounding as rnd
from smap_core.arith.interval import Interval, matmul

flint.ctx.prec = 200
arb = flint.arb

CASES: Counter[str] = Counter()
REGIMES = ["unit", "straddle", "degenerate", "huge", "tiny", "mixed", "wide"]
SHAPES = [(), (1,), (3, 1, 2), (40,), (6, 7)]
POINTS_PER_EXAMPLE = 2100


@pytest.fixture(scope="module", autouse=True)
def _report_case_counts():
    yield
    write_case_report("interval", CASES)


# ---------------------------------------------------------------------------- generators
def _magnitudes(rng: np.random.Generator, regime: str, shape: tuple[int, ...]) -> np.ndarray:
    size = shape
    if regime == "unit":
        return rng.uniform(-2.0, 2.0, size)
    if regime == "huge":
        return rng.choice([-1.0, 1.0], size) * 10.0 ** rng.uniform(100, 307.5, size)
    if regime == "tiny":
        return rng.choice([-1.0, 1.0], size) * 10.0 ** rng.uniform(-323, -290, size)
    if regime == "mixed":
        return rng.choice([-1.0, 1.0], size) * 10.0 ** rng.uniform(-20, 20, size)
    if regime == "wide":
        return rng.uniform(-40.0, 40.0, size)
    return rng.uniform(-3.0, 3.0, size)


def make_interval(rng: np.random.Generator, regime: str, shape: tuple[int, ...]) -> Interval:
    """Random valid intervals of one regime (a few exact zeros and points mixed in)."""
    a = _magnitudes(rng, regime, shape)
    if regime == "degenerate":
        b = a.copy()
    elif regime == "straddle":
        a = -np.abs(a)
        b = np.abs(_magnitudes(rng, regime, shape))
    elif regime == "wide":
        b = a + rng.uniform(0.0, 25.0, shape)
    elif regime in ("unit", "mixed"):
        b = a + np.abs(a) * 10.0 ** rng.uniform(-12, 0.5, shape)
    else:
        b = _magnitudes(rng, regime, shape)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    if np.size(lo):
        special = rng.random(shape) < 0.03
        lo = np.where(special, 0.0, lo)
        hi = np.where(special, np.maximum(hi, 0.0), hi)
    return Interval(lo, hi)


def sample_points(rng: np.random.Generator, X: Interval, n_points: int) -> np.ndarray:
    """``n_points`` points in each element of X, shape ``(n_points, *X.shape)``; endpoints included."""
    t = rng.random((n_points, *X.shape))
    t[: max(1, n_points // 10)] = 0.0
    t[max(1, n_points // 10) : max(2, n_points // 5)] = 1.0
    with np.errstate(over="ignore", invalid="ignore"):
        x = X.lo * (1.0 - t) + X.hi * t
    return np.clip(x, X.lo, X.hi)


def _points_per_element(shape: tuple[int, ...]) -> int:
    return max(1, POINTS_PER_EXAMPLE // max(1, int(np.prod(shape))))


def assert_contains(name: str, R: Interval, exact: Callable[..., Any], *points: np.ndarray,
                    known_range: tuple[float, float] = (-math.inf, math.inf)) -> None:
    """Assert (with arb) that ``exact(*points)`` lies in ``R`` elementwise; counts the cases.

    A bound at or beyond ``known_range`` (e.g. ``[-1, 1]`` for sin and cos) holds without
    a check: arb cannot separate ``cos(1e-300)`` from 1 at 200 bits.
    """
    klo, khi = known_range
    shape = np.broadcast_shapes(R.shape, *(np.shape(p) for p in points))
    lo = np.broadcast_to(R.lo, shape).ravel().tolist()
    hi = np.broadcast_to(R.hi, shape).ravel().tolist()
    cols = [np.broadcast_to(p, shape).ravel().tolist() for p in points]
    for i, (l, h) in enumerate(zip(lo, hi)):
        v = exact(*(arb(c[i]) for c in cols))
        if l > klo:
            assert arb(l) <= v, f"{name}: lower bound {l!r} > exact {v} at {[c[i] for c in cols]}"
        if h < khi:
            assert v <= arb(h), f"{name}: upper bound {h!r} < exact {v} at {[c[i] for c in cols]}"
    CASES[name] += len(lo)


# ---------------------------------------------------------------------------- unary operations
def _arb_pow(n: int) -> Callable[[Any], Any]:
    def f(x: Any) -> Any:
        return x**n if n >= 0 else 1 / x ** (-n)

    return f


UNARY: dict[str, tuple[Callable[[Interval], Interval], Callable[[Any], Any]]] = {
    "neg": (lambda X: -X, lambda x: -x),
    "abs": (lambda X: abs(X), lambda x: abs(x)),
    "square": (lambda X: X.square(), lambda x: x * x),
    "pow2": (lambda X: X**2, _arb_pow(2)),
    "pow3": (lambda X: X**3, _arb_pow(3)),
    "pow4": (lambda X: X**4, _arb_pow(4)),
    "pow7": (lambda X: X**7, _arb_pow(7)),
    "pow_neg2": (lambda X: X**-2, _arb_pow(-2)),
    "pow_neg3": (lambda X: X ** (-3), _arb_pow(-3)),
    "sqrt": (lambda X: X.sqrt(), lambda x: x.sqrt()),
    "exp": (lambda X: X.exp(), lambda x: x.exp()),
    "sin": (lambda X: X.sin(), lambda x: x.sin()),
    "cos": (lambda X: X.cos(), lambda x: x.cos()),
}


def _unary_body(op: str, seed: int, regime: str, shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(seed)
    F, f = UNARY[op]
    X = make_interval(rng, regime, shape)
    if op == "sqrt":
        X = Interval(np.abs(X.lo) * (X.lo > 0), np.maximum(X.hi, np.abs(X.lo)))
    if op == "exp" and regime == "huge":
        X = Interval(np.clip(X.lo, -800, 800), np.clip(X.hi, -800, 800))
    x = sample_points(rng, X, _points_per_element(shape))
    with np.errstate(all="ignore"):
        R = F(X)
    assert R.shape == X.shape
    if op.startswith("pow_neg"):
        # x = 0 has no power; there R must be the entire line (0 in X)
        zero = x == 0.0
        assert (np.broadcast_to(R.lo, x.shape)[zero] == -np.inf).all()
        x = np.where(zero, 1.0, x)
        assert (R.lo[X.contains_zero()] == -np.inf).all() and (R.hi[X.contains_zero()] == np.inf).all()
    if op == "exp":
        # arb cannot compare exp of huge arguments with float bounds cheaply: cap them
        keep = np.abs(x) < 800
        x = np.where(keep, x, 0.0)
        X = X.hull(Interval.point(0.0 * X.lo))
        R = X.exp()
    known = (-1.0, 1.0) if op in ("sin", "cos") else (0.0, math.inf) if op in ("exp", "sqrt", "abs", "square", "pow2", "pow4") else (-math.inf, math.inf)
    assert_contains(op, R, f, x, known_range=known)


@pytest.mark.parametrize("op", sorted(UNARY))
@given(seed=st.integers(0, 2**32 - 1), regime=st.sampled_from(REGIMES), shape=st.sampled_from(SHAPES))
@settings(max_examples=50, deadline=None)
def test_unary_containment(op: str, seed: int, regime: str, shape: tuple[int, ...]) -> None:
    _unary_body(op, seed, regime, shape)


@pytest.mark.slow
@pytest.mark.parametrize("op", sorted(UNARY))
@given(seed=st.integers(0, 2**32 - 1), regime=st.sampled_from(REGIMES), shape=st.sampled_from(SHAPES))
@settings(max_examples=500, deadline=None)
def test_unary_containment_sweep(op: str, seed: int, regime: str, shape: tuple[int, ...]) -> None:
    _unary_body(op, seed, regime, shape)


# ---------------------------------------------------------------------------- sin / cos over periods
def _trig_body(fname: str, seed: int, center_scale: float, width_scale: float) -> None:
    rng = np.random.default_rng(seed)
    n = 200
    c = rng.uniform(-1.0, 1.0, n) * center_scale
    w = rng.uniform(0.0, 1.0, n) * width_scale
    # half the intervals start or end exactly at the float nearest a critical point
    k = np.round(c / (np.pi / 2)) * (np.pi / 2)
    c = np.where(rng.random(n) < 0.5, k, c)
    X = Interval(c, c + w)
    x = sample_points(rng, X, 10)
    R = getattr(X, fname)()
    assert ((R.lo >= -1.0) & (R.hi <= 1.0)).all()
    assert_contains(f"{fname}_periods", R, lambda v: getattr(v, fname)(), x, known_range=(-1.0, 1.0))


@pytest.mark.parametrize("fname", ["sin", "cos"])
@given(seed=st.integers(0, 2**32 - 1), center_scale=st.sampled_from([1.0, 10.0, 1e3, 1e5, 2.0**20]),
       width_scale=st.sampled_from([1e-12, 1e-3, 1.0, 3.0, 7.0, 20.0]))
@settings(max_examples=50, deadline=None)
def test_sin_cos_several_periods(fname: str, seed: int, center_scale: float, width_scale: float) -> None:
    _trig_body(fname, seed, center_scale, width_scale)


@pytest.mark.slow
@pytest.mark.parametrize("fname", ["sin", "cos"])
@given(seed=st.integers(0, 2**32 - 1), center_scale=st.sampled_from([1.0, 10.0, 1e3, 1e5, 2.0**20]),
       width_scale=st.sampled_from([1e-12, 1e-3, 1.0, 3.0, 7.0, 20.0]))
@settings(max_examples=500, deadline=None)
def test_sin_cos_several_periods_sweep(fname: str, seed: int, center_scale: float, width_scale: float) -> None:
    _trig_body(fname, seed, center_scale, width_scale)


def _exact_trig_range(fname: str, lo: float, hi: float) -> tuple[float, float]:
    """The exact range of sin/cos over [lo, hi] (mpmath, 60 digits), as mpf."""
    with mpmath.workdps(60):
        a, b = mpmath.mpf(lo), mpmath.mpf(hi)
        f = mpmath.sin if fname == "sin" else mpmath.cos
        vals = [f(a), f(b)]
        off = mpmath.pi / 2 if fname == "sin" else 0
        # maxima at off + 2k pi, minima at off + pi + 2k pi
        for base, val in ((off, 1), (off + mpmath.pi, -1)):
            k = mpmath.ceil((a - base) / (2 * mpmath.pi))
            if base + 2 * k * mpmath.pi <= b:
                vals.append(mpmath.mpf(val))
        return min(vals), max(vals)


@pytest.mark.parametrize("fname", ["sin", "cos"])
@given(seed=st.integers(0, 2**32 - 1), width=st.sampled_from([1e-9, 1e-3, 0.5, 2.0, 5.0]))
@settings(max_examples=20, deadline=None)
def test_sin_cos_tightness(fname: str, seed: int, width: float) -> None:
    """The enclosure exceeds the exact range (mpmath) by at most the library margin."""
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-10.0, 10.0, 40)
    hi = lo + rng.uniform(0.0, width, 40)
    R = getattr(Interval(lo, hi), fname)()
    for i in range(lo.size):
        emin, emax = _exact_trig_range(fname, lo[i], hi[i])
        tol = 1e-13 * max(1.0, abs(float(emin))) + 1e-18
        assert mpmath.mpf(R.lo[i]) <= emin and float(emin) - R.lo[i] <= tol
        assert mpmath.mpf(R.hi[i]) >= emax and R.hi[i] - float(emax) <= tol


def test_reductions_over_all_axes_and_vector_products() -> None:
    X = Interval(np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([[1.0, 2.0], [3.0, 4.0]]) + 0.5)
    S = X.sum()
    assert S.shape == () and S.lo <= 10.0 <= 12.0 <= S.hi
    P = X.prod()
    assert P.shape == () and P.lo <= 24.0 and P.hi >= 1.5 * 2.5 * 3.5 * 4.5
    assert X.prod(axis=1).shape == (2,) and X.sum(axis=(0, 1)).shape == ()
    v = Interval(np.array([1.0, 2.0]), np.array([1.5, 2.5]))
    d = v @ v
    assert d.shape == () and d.lo <= 5.0 and d.hi >= 1.5**2 + 2.5**2
    assert (v @ np.eye(2)).shape == (2,) and (np.eye(2) @ v).shape == (2,)
    E = Interval(np.zeros((2, 0)), np.zeros((2, 0)))
    assert E.sum(axis=1).shape == (2,) and (E.sum(axis=1).lo <= 0).all()


def test_known_tight_ranges() -> None:
    sq = Interval(-1.0, 2.0).square()
    assert sq.lo == 0.0 and 4.0 <= sq.hi <= 4.0 * (1 + 4 * 2.0**-52)
    p2 = Interval(-1.0, 2.0) ** 2
    assert p2.lo == 0.0 and 4.0 <= p2.hi <= 4.0 * (1 + 4 * 2.0**-52)
    p3 = Interval(-2.0, 1.0) ** 3
    assert -8.0 * (1 + 4 * 2.0**-52) <= p3.lo <= -8.0 and 1.0 <= p3.hi <= 1.0 + 1e-15
    s = Interval(0.0, np.pi).sin()
    assert s.hi >= 1.0 and s.hi - 1.0 <= 1e-15 and -1e-15 <= s.lo <= 0.0
    c = Interval(0.0, 2 * np.pi).cos()
    assert c.lo == -1.0 and c.hi == 1.0
    c = Interval(0.1, 0.2).cos()
    assert math.cos(0.2) - 1e-14 <= c.lo <= math.cos(0.2) and math.cos(0.1) <= c.hi <= math.cos(0.1) + 1e-14
    assert (Interval(-1.0, 2.0) * Interval(-1.0, 2.0)).lo <= -2.0  # dependency: not tight, but valid
    w = Interval(-100.0, 100.0).sin()
    assert w.lo == -1.0 and w.hi == 1.0
    big = Interval(1e30, 1e30).sin()
    assert big.lo == -1.0 and big.hi == 1.0  # beyond SIN_COS_MAX_ARG: trivial range
    e = Interval(0.0, 1.0).exp()
    assert 1.0 - 1e-14 <= e.lo <= 1.0 and math.e <= e.hi <= math.e * (1 + 1e-14)
    r = Interval(4.0, 9.0).sqrt()
    assert 2.0 - 1e-15 <= r.lo <= 2.0 and 3.0 <= r.hi <= 3.0 + 1e-15
    a = abs(Interval(-3.0, 2.0))
    assert a.lo == 0.0 and a.hi == 3.0
    assert (Interval(2.0, 3.0) ** 0).lo == 1.0
    inv = Interval(2.0, 4.0) ** -1
    assert 0.25 - 1e-16 <= inv.lo <= 0.25 and 0.5 <= inv.hi <= 0.5 + 1e-16


# ---------------------------------------------------------------------------- binary operations
BINARY: dict[str, tuple[Callable[[Any, Any], Any], Callable[[Any, Any], Any]]] = {
    "add": (lambda a, b: a + b, lambda x, y: x + y),
    "sub": (lambda a, b: a - b, lambda x, y: x - y),
    "mul": (lambda a, b: a * b, lambda x, y: x * y),
    "div": (lambda a, b: a / b, lambda x, y: x / y),
}
OPERANDS = ["iv-iv", "iv-float", "float-iv", "iv-pyfloat", "pyfloat-iv", "iv-iv-broadcast"]


def _binary_body(op: str, seed: int, regime_a: str, regime_b: str, operands: str, shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(seed)
    F, f = BINARY[op]
    X = make_interval(rng, regime_a, shape)
    shape_b = shape
    if operands == "iv-iv-broadcast":
        shape_b = (1,) * len(shape) if shape else ()
    Y = make_interval(rng, regime_b, shape_b)
    n = _points_per_element(shape)
    x = sample_points(rng, X, n)
    y = sample_points(rng, Y, n)
    with np.errstate(all="ignore"):
        if operands in ("iv-iv", "iv-iv-broadcast"):
            R = F(X, Y)
        elif operands == "iv-float":
            y = Y.lo
            R = F(X, y)
        elif operands == "float-iv":
            x = X.lo
            R = F(x, Y)  # ndarray op Interval -> Interval.__rop__ (__array_ufunc__ = None)
        elif operands == "iv-pyfloat":
            y = float(np.ravel(Y.lo)[0]) if Y.size else 1.0
            R = F(X, y)
        else:
            x = float(np.ravel(X.lo)[0]) if X.size else 1.0
            R = F(x, Y)
    assert isinstance(R, Interval)
    if op == "div":
        # points with y == 0 have no quotient; there R must be the entire line
        shp = np.broadcast_shapes(np.shape(x), np.shape(y), R.shape)
        xx, yy = np.broadcast_to(x, shp), np.broadcast_to(y, shp)
        zero = yy == 0.0
        assert (np.broadcast_to(R.lo, shp)[zero] == -np.inf).all()
        assert (np.broadcast_to(R.hi, shp)[zero] == np.inf).all()
        x, y = np.where(zero, 0.0, xx), np.where(zero, 1.0, yy)
    assert_contains(op, R, f, x, y)


@pytest.mark.parametrize("op", sorted(BINARY))
@given(seed=st.integers(0, 2**32 - 1), regime_a=st.sampled_from(REGIMES), regime_b=st.sampled_from(REGIMES),
       operands=st.sampled_from(OPERANDS), shape=st.sampled_from(SHAPES))
@settings(max_examples=60, deadline=None)
def test_binary_containment(op: str, seed: int, regime_a: str, regime_b: str, operands: str,
                            shape: tuple[int, ...]) -> None:
    _binary_body(op, seed, regime_a, regime_b, operands, shape)


@pytest.mark.slow
@pytest.mark.parametrize("op", sorted(BINARY))
@given(seed=st.integers(0, 2**32 - 1), regime_a=st.sampled_from(REGIMES), regime_b=st.sampled_from(REGIMES),
       operands=st.sampled_from(OPERANDS), shape=st.sampled_from(SHAPES))
@settings(max_examples=600, deadline=None)
def test_binary_containment_sweep(op: str, seed: int, regime_a: str, regime_b: str, operands: str,
                                  shape: tuple[int, ...]) -> None:
    _binary_body(op, seed, regime_a, regime_b, operands, shape)


def test_division_by_interval_containing_zero_is_entire() -> None:
    R = Interval(1.0, 2.0) / Interval(-1.0, 1.0)
    assert R.lo == -np.inf and R.hi == np.inf
    R = Interval(np.array([1.0, 1.0]), np.array([2.0, 2.0])) / Interval(np.array([0.0, 1.0]), np.array([1.0, 2.0]))
    assert R.lo[0] == -np.inf and R.hi[0] == np.inf and 0.5 - 1e-15 <= R.lo[1] <= 0.5
    R = 1.0 / Interval(0.0, 0.0)
    assert R.lo == -np.inf and R.hi == np.inf
    R = Interval(1.0, 2.0) / 0.0
    assert R.lo == -np.inf and R.hi == np.inf


def test_products_with_infinite_bounds() -> None:
    R = Interval(0.0, 1.0) * Interval(1.0, np.inf)
    assert R.lo <= 0.0 and R.hi == np.inf
    R = Interval(0.0, 0.0) * Interval(-np.inf, np.inf)
    assert R.lo <= 0.0 <= R.hi
    R = Interval(-np.inf, np.inf) + Interval(1.0, 2.0)
    assert R.lo == -np.inf and R.hi == np.inf
    R = Interval(1e300, 1e300) * Interval(1e300, 1e300)
    assert R.hi == np.inf  # overflow: the lower bound is valid but may be trivial
    R = Interval(-1e300, -1e300) * Interval(1e300, 1e300)
    assert R.lo == -np.inf


def test_mpmath_cross_check_subsample() -> None:
    """An independent oracle (mpmath, 60 digits) on a subsample of every operation."""
    rng = np.random.default_rng(1234)
    mpmath.mp.dps = 60
    for regime in REGIMES:
        X = make_interval(rng, regime, (30,))
        Y = make_interval(rng, regime, (30,))
        x = sample_points(rng, X, 5)
        y = sample_points(rng, Y, 5)
        with np.errstate(all="ignore"):
            results = {"add": (X + Y, lambda a, b: a + b), "sub": (X - Y, lambda a, b: a - b),
                       "mul": (X * Y, lambda a, b: a * b)}
        for name, (R, f) in results.items():
            for i in range(x.size):
                j = i % 30
                v = f(mpmath.mpf(x.ravel()[i]), mpmath.mpf(y.ravel()[i]))
                assert mpmath.mpf(R.lo[j]) <= v <= mpmath.mpf(R.hi[j]), (name, regime)
        S, C = X.sin(), X.cos()
        for i in range(x.size):
            j = i % 30
            xv = mpmath.mpf(x.ravel()[i])
            assert mpmath.mpf(S.lo[j]) <= mpmath.sin(xv) <= mpmath.mpf(S.hi[j])
            assert mpmath.mpf(C.lo[j]) <= mpmath.cos(xv) <= mpmath.mpf(C.hi[j])


# ---------------------------------------------------------------------------- reductions, matmul
def _sum_prod_body(seed: int, regime: str, axis: int) -> None:
    rng = np.random.default_rng(seed)
    X = make_interval(rng, regime, (7, 5, 4))
    x = sample_points(rng, X, 120)  # (120, 7, 5, 4)
    with np.errstate(all="ignore"):
        S = X.sum(axis=axis)
        P = X.prod(axis=axis)
    ax = axis + 1 if axis >= 0 else axis
    xs = np.moveaxis(x, ax, -1).reshape(-1, X.shape[axis])
    Sf = np.broadcast_to(S.lo, np.moveaxis(x, ax, -1).shape[:-1]).ravel()
    Sh = np.broadcast_to(S.hi, np.moveaxis(x, ax, -1).shape[:-1]).ravel()
    Pl = np.broadcast_to(P.lo, np.moveaxis(x, ax, -1).shape[:-1]).ravel()
    Ph = np.broadcast_to(P.hi, np.moveaxis(x, ax, -1).shape[:-1]).ravel()
    for i in range(xs.shape[0]):
        terms = [arb(v) for v in xs[i].tolist()]
        s = sum(terms[1:], terms[0])
        p = terms[0]
        for t in terms[1:]:
            p = p * t
        if Sf[i] != -math.inf:
            assert arb(Sf[i]) <= s
        if Sh[i] != math.inf:
            assert s <= arb(Sh[i])
        if Pl[i] != -math.inf:
            assert arb(Pl[i]) <= p
        if Ph[i] != math.inf:
            assert p <= arb(Ph[i])
    CASES["sum"] += xs.shape[0]
    CASES["prod"] += xs.shape[0]


@given(seed=st.integers(0, 2**32 - 1), regime=st.sampled_from(REGIMES), axis=st.sampled_from([0, 1, 2, -1]))
@settings(max_examples=40, deadline=None)
def test_sum_prod_containment(seed: int, regime: str, axis: int) -> None:
    _sum_prod_body(seed, regime, axis)


@pytest.mark.slow
@given(seed=st.integers(0, 2**32 - 1), regime=st.sampled_from(REGIMES), axis=st.sampled_from([0, 1, 2, -1]))
@settings(max_examples=400, deadline=None)
def test_sum_prod_containment_sweep(seed: int, regime: str, axis: int) -> None:
    _sum_prod_body(seed, regime, axis)


MATMUL_SHAPES = [((3, 3), (3, 3)), ((5, 6, 6), (5, 6, 6)), ((4, 1, 3, 6), (2, 6, 2)), ((6,), (6, 6)),
                 ((6, 6), (6,)), ((2, 6, 6), (6, 6))]


def _matmul_body(seed: int, regime: str, method: str, kinds: str, shapes: tuple) -> None:
    rng = np.random.default_rng(seed)
    sa, sb = shapes
    A = make_interval(rng, regime, sa)
    B = make_interval(rng, regime, sb)
    out_size = int(np.prod(np.matmul(np.zeros(sa), np.zeros(sb)).shape))
    n_pts = max(4, 3000 // out_size)
    a = sample_points(rng, A, n_pts)
    b = sample_points(rng, B, n_pts)
    with np.errstate(all="ignore"):
        if kinds == "iv@iv":
            R = matmul(A, B, method=method)
        elif kinds == "iv@float":
            b = np.broadcast_to(B.lo, (n_pts, *sb))
            R = matmul(A, B.lo, method=method) if method == "midrad" else A @ B.lo
        else:
            a = np.broadcast_to(A.lo, (n_pts, *sa))
            R = matmul(A.lo, B, method=method) if method == "midrad" else A.lo @ B
    expected_shape = np.matmul(np.zeros(sa), np.zeros(sb)).shape
    assert R.shape == expected_shape
    # exact products of the sampled members, in arb, one sample at a time
    count = 0
    for p in range(n_pts):
        A2 = a[p] if len(sa) > 1 else a[p][None, :]
        B2 = b[p] if len(sb) > 1 else b[p][:, None]
        batch = np.broadcast_shapes(A2.shape[:-2], B2.shape[:-2])
        m, k, nn = A2.shape[-2], A2.shape[-1], B2.shape[-1]
        Af = np.broadcast_to(A2, (*batch, m, k)).reshape(-1, m, k)
        Bf = np.broadcast_to(B2, (*batch, k, nn)).reshape(-1, k, nn)
        Lf = R.lo.reshape(-1, m, nn)
        Hf = R.hi.reshape(-1, m, nn)
        for t in range(Af.shape[0]):
            Aa = [[arb(v) for v in row] for row in Af[t].tolist()]
            Bb = [[arb(v) for v in row] for row in Bf[t].tolist()]
            for i in range(m):
                for j in range(nn):
                    s = Aa[i][0] * Bb[0][j]
                    for q in range(1, k):
                        s = s + Aa[i][q] * Bb[q][j]
                    if Lf[t, i, j] != -math.inf:
                        assert arb(Lf[t, i, j]) <= s, (method, kinds, regime)
                    if Hf[t, i, j] != math.inf:
                        assert s <= arb(Hf[t, i, j]), (method, kinds, regime)
                    count += 1
    CASES[f"matmul_{method}"] += count


@pytest.mark.parametrize("method", ["infsup", "midrad"])
@given(seed=st.integers(0, 2**32 - 1), regime=st.sampled_from(REGIMES),
       kinds=st.sampled_from(["iv@iv", "iv@float", "float@iv"]), shapes=st.sampled_from(MATMUL_SHAPES))
@settings(max_examples=40, deadline=None)
def test_matmul_containment(method: str, seed: int, regime: str, kinds: str, shapes: tuple) -> None:
    _matmul_body(seed, regime, method, kinds, shapes)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["infsup", "midrad"])
@given(seed=st.integers(0, 2**32 - 1), regime=st.sampled_from(REGIMES),
       kinds=st.sampled_from(["iv@iv", "iv@float", "float@iv"]), shapes=st.sampled_from(MATMUL_SHAPES))
@settings(max_examples=400, deadline=None)
def test_matmul_containment_sweep(method: str, seed: int, regime: str, kinds: str, shapes: tuple) -> None:
    _matmul_body(seed, regime, method, kinds, shapes)


def test_matmul_tightness_infsup_vs_exact_interval_product() -> None:
    """inf-sup matmul is within a few ulps of the exact interval product; midrad within 1.5x radius."""
    rng = np.random.default_rng(5)
    A = make_interval(rng, "unit", (20, 4, 4))
    B = make_interval(rng, "unit", (20, 4, 4))
    R = A @ B
    M = matmul(A, B, method="midrad")
    lo_exact = np.zeros((20, 4, 4))
    hi_exact = np.zeros((20, 4, 4))
    for t in range(20):
        for i in range(4):
            for j in range(4):
                lo_s, hi_s = 0.0, 0.0
                for q in range(4):
                    c = [A.lo[t, i, q] * B.lo[t, q, j], A.lo[t, i, q] * B.hi[t, q, j],
                         A.hi[t, i, q] * B.lo[t, q, j], A.hi[t, i, q] * B.hi[t, q, j]]
                    lo_s += min(c)
                    hi_s += max(c)
                lo_exact[t, i, j], hi_exact[t, i, j] = lo_s, hi_s
    scale = np.abs(lo_exact) + np.abs(hi_exact) + 1.0
    assert (np.abs(R.lo - lo_exact) <= 1e-13 * scale).all()
    assert (np.abs(R.hi - hi_exact) <= 1e-13 * scale).all()
    assert ((M.hi - M.lo) <= 1.5 * (hi_exact - lo_exact) + 1e-12 * scale).all()
    assert ((M.lo <= R.lo + 1e-12 * scale) & (M.hi >= R.hi - 1e-12 * scale)).all()


# ---------------------------------------------------------------------------- measures and sets
@given(seed=st.integers(0, 2**32 - 1), regime=st.sampled_from(REGIMES))
@settings(max_examples=40, deadline=None)
def test_mid_rad_width_enclose(seed: int, regime: str) -> None:
    rng = np.random.default_rng(seed)
    X = make_interval(rng, regime, (3000,))
    m, r = X.midrad()
    assert (X.mid() == m).all() and (X.rad() == r).all()
    assert ((X.lo <= m) & (m <= X.hi)).all() and (r >= 0).all()
    w = X.width()
    for i in range(3000):
        if np.isfinite(r[i]):  # exact rational comparison: m - r <= lo and hi <= m + r
            assert Fraction(m[i]) - Fraction(r[i]) <= Fraction(X.lo[i])
            assert Fraction(X.hi[i]) <= Fraction(m[i]) + Fraction(r[i])
        if np.isfinite(w[i]):
            assert Fraction(X.hi[i]) - Fraction(X.lo[i]) <= Fraction(w[i])
    CASES["midrad"] += 3000
    assert (X.mag() >= X.mig()).all()


def test_mid_rad_special() -> None:
    E = Interval.entire((2,))
    assert (E.mid() == 0.0).all() and (E.rad() == np.inf).all()
    H = Interval(np.array([1.0]), np.array([np.inf]))
    assert np.isfinite(H.mid()).all() and H.rad()[0] == np.inf
    P = Interval.point(np.array([5e-324, 3.0]))
    m, r = P.midrad()
    assert (m == P.lo).all() and (r >= 0).all()


def test_set_operations() -> None:
    X = Interval(np.array([0.0, 2.0]), np.array([1.0, 5.0]))
    Y = Interval(np.array([0.5, 6.0]), np.array([3.0, 7.0]))
    H = X.hull(Y)
    assert (H.lo == [0.0, 2.0]).all() and (H.hi == [3.0, 7.0]).all()
    assert (iv.hull(X, Y).lo == H.lo).all()
    assert (X.intersects(Y) == [True, False]).all()
    Z = X[0].intersection(Y[0])
    assert Z.lo == 0.5 and Z.hi == 1.0
    with pytest.raises(ValueError, match="empty intersection"):
        X.intersection(Y)
    assert (X.contains(np.array([0.5, 5.0])) == [True, True]).all()
    assert (X.contains(np.array([1.5, 1.0])) == [False, False]).all()
    assert X.contains(np.array([[0.0], [1.0]])).shape == (2, 2)
    assert (X.subset(H)).all() and not (H.subset(X)).all()
    assert (Interval(0.2, 0.3).interior(Interval(0.0, 1.0)))
    assert (X.contains_zero() == [True, False]).all()
    assert (Interval.point(np.array([1.0, 2.0])).is_point()).all()
    assert (X.maximum(Y).hi == [3.0, 7.0]).all() and (X.minimum(Y).lo == [0.0, 2.0]).all()


# ---------------------------------------------------------------------------- the generic-type contract
def test_generic_type_contract() -> None:
    rng = np.random.default_rng(0)
    X = make_interval(rng, "unit", (4, 3, 3))
    F = rng.standard_normal((3, 3))
    assert isinstance(F * X, Interval) and isinstance(X * F, Interval)
    assert isinstance(F + X, Interval) and isinstance(F - X, Interval) and isinstance(F / X, Interval)
    assert isinstance(2.0 * X, Interval) and isinstance(X - 1, Interval) and isinstance(1 - X, Interval)
    assert isinstance(np.float64(2.0) * X, Interval)
    assert (F @ X).shape == (4, 3, 3) and (X @ F).shape == (4, 3, 3) and (X @ X).shape == (4, 3, 3)
    assert isinstance(F @ X, Interval)
    assert X[0].shape == (3, 3) and X[..., 0].shape == (4, 3) and X[:, None].shape == (4, 1, 3, 3)
    assert X[np.array([0, 2])].shape == (2, 3, 3) and X[..., None].shape == (4, 3, 3, 1)
    assert X[1:3, ..., 0].shape == (2, 3)
    assert X.shape == (4, 3, 3) and X.ndim == 3 and X.size == 36 and len(X) == 4
    assert X.swapaxes(0, 2).shape == (3, 3, 4)
    assert (X.mT.lo == np.swapaxes(X.lo, -1, -2)).all()
    assert X.T.shape == (3, 3, 4) and X.transpose((1, 0, 2)).shape == (3, 4, 3)
    assert X.reshape(12, 3).shape == (12, 3) and X.reshape((2, 18)).shape == (2, 18)
    assert X[0].broadcast_to((5, 3, 3)).shape == (5, 3, 3)
    S = Interval._stack([X[0], F, X[1]], axis=0)
    assert S.shape == (3, 3, 3) and (S.lo[1] == F).all() and (S.hi[1] == F).all()
    C = Interval._concatenate([X, F[None]], axis=0)
    assert C.shape == (5, 3, 3)
    assert isinstance(algebra.stack([F, X[0]], axis=-1), Interval)
    assert isinstance(algebra.concatenate([X[0], F], axis=0), Interval)
    assert isinstance(algebra.sin(X), Interval) and isinstance(algebra.cos(X), Interval)
    assert algebra.transpose(X).shape == (4, 3, 3)
    assert not algebra.is_float(X)
    assert isinstance(iv.stack([X[0], F]), Interval) and isinstance(iv.concatenate([X[0], F]), Interval)
    assert isinstance(iv.sin(X), Interval) and isinstance(iv.sqrt(abs(X)), Interval)
    assert isinstance(iv.exp(X), Interval) and isinstance(iv.square(X), Interval)
    assert isinstance(iv.point(F), Interval)
    assert isinstance(-X, Interval) and +X is X
    # a float operand stands for its exact value: the point interval contains it
    P = Interval.point(F)
    assert (P.lo == F).all() and (P.hi == F).all()
    # huge Python ints are widened, not rounded
    Q = Interval.point(0.0) + (2**60 + 1)
    assert Q.lo <= 2**60 + 1 <= Q.hi
    assert "Interval(" in repr(P)
    assert X.copy().lo is not X.lo


def test_unknown_operand_types_return_notimplemented() -> None:
    class Other:
        def __radd__(self, other: Any) -> str:
            return "other"

        def __rmul__(self, other: Any) -> str:
            return "other"

        def __rmatmul__(self, other: Any) -> str:
            return "other"

    X = Interval(0.0, 1.0)
    assert X + Other() == "other" and X * Other() == "other"

    class Generic:
        @classmethod
        def _stack(cls, items: Any, axis: int) -> str:
            return "generic stack"

        @classmethod
        def _concatenate(cls, items: Any, axis: int) -> str:
            return "generic concatenate"

    assert Interval._stack([X, Generic()], 0) == "generic stack"
    assert algebra.concatenate([X[None], Generic()], 0) == "generic concatenate"
    assert Interval(np.zeros((2, 2)), np.ones((2, 2))) @ Other() == "other"


# ---------------------------------------------------------------------------- bad input
def test_bad_input() -> None:
    with pytest.raises(ValueError, match="NaN"):
        Interval(np.array([np.nan]), np.array([1.0]))
    with pytest.raises(ValueError, match="lower bound > upper bound"):
        Interval(np.array([2.0, 1.0]), np.array([3.0, 0.0]))
    with pytest.raises(ValueError, match=r"shape \(2,\).*shape \(3,\)"):
        Interval(np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="empty interval"):
        Interval(np.inf, np.inf)
    with pytest.raises(ValueError, match="empty interval"):
        Interval(-np.inf, -np.inf)
    with pytest.raises(ValueError, match="NaN"):
        Interval.point(np.array([1.0, np.nan]))
    with pytest.raises(ValueError, match="NaN"):
        Interval(0.0, 1.0) + np.nan
    with pytest.raises(ValueError, match="entirely below 0"):
        Interval(-2.0, -1.0).sqrt()
    with pytest.raises(ValueError, match="integer exponent"):
        Interval(1.0, 2.0) ** 0.5
    with pytest.raises(ValueError, match=r"expected \(\.\.\., m, k\) @ \(\.\.\., k, n\)"):
        Interval(np.zeros((2, 3)), np.zeros((2, 3))) @ np.zeros((2, 3))
    with pytest.raises(ValueError, match="unknown method"):
        matmul(Interval(np.zeros((2, 2)), np.zeros((2, 2))), np.eye(2), method="fast")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dtype"):
        Interval(0.0, 1.0) * np.array([1j])
    with pytest.raises(ValueError, match="expected a float array"):
        Interval.point(object())


def test_frozen_and_rounding_module_is_the_only_rounder() -> None:
    X = Interval(0.0, 1.0)
    with pytest.raises(AttributeError):
        X.lo = np.array(2.0)  # type: ignore[misc]
    from smap_core.arith import interval_endpoints

    for module in (iv, interval_endpoints):
        src = open(module.__file__).read()
        assert "nextafter" not in src  # all outward rounding goes through smap_core.arith.rounding
    assert rnd.down is not None


# ---------------------------------------------------------------------------- large arrays (sliced evaluation)
def _large_cases(X: Interval, Y: Interval, y: np.ndarray) -> dict[str, Any]:
    return {
        "mul": (X * Y, iv._mul_k(X.lo, X.hi, Y.lo, Y.hi)),
        "mul_point": (X * y, iv._mul_point_k(X.lo, X.hi, y)),
        "rmul_point": (y * X, iv._mul_point_k(X.lo, X.hi, y)),
        "add": (X + Y, iv._add_k(X.lo, X.hi, Y.lo, Y.hi)),
        "sub": (X - Y, iv._add_k(X.lo, X.hi, -Y.hi, -Y.lo)),
        "rsub": (y - X, iv._add_k(y, y, -X.hi, -X.lo)),
        "div": (X / Y, iv._div_k(X.lo, X.hi, Y.lo, Y.hi)),
        "sin": (X.sin(), iv._trig_k(X.lo, X.hi, 0.5)),
        "cos": (Y.cos(), iv._trig_k(Y.lo, Y.hi, 0.0)),
    }


@pytest.mark.parametrize("shape_a,shape_b", [((70000,), (70000,)), ((300, 300), (300, 300)), ((5, 40000), (5, 40000)),
                                             ((100000, 2), (2,)), ((1, 70000), (70000,)), ((70000, 1), (1,))])
def test_large_arrays_match_unsliced_kernels(shape_a: tuple[int, ...], shape_b: tuple[int, ...]) -> None:
    """Big arrays run in cache-sized slices; the bits must equal the one-shot kernels."""
    rng = np.random.default_rng(11)
    X = make_interval(rng, "unit", shape_a)
    Y = make_interval(rng, "straddle", shape_b)
    y = Y.lo
    with np.errstate(all="ignore"):
        cases = _large_cases(X, Y, y)
    for name, (R, (lo, hi)) in cases.items():
        assert R.shape == np.broadcast_shapes(np.shape(lo), np.shape(hi)), name
        assert np.array_equal(R.lo, np.broadcast_to(lo, R.shape)), name
        assert np.array_equal(R.hi, np.broadcast_to(hi, R.shape)), name
    # and containment on a subsample of the big product
    x = sample_points(rng, X, 1)[0]
    yy = sample_points(rng, Y, 1)[0]
    R = X * Y
    idx = rng.integers(0, R.size, 2000)
    assert_contains("mul_large", Interval(R.lo.ravel()[idx], R.hi.ravel()[idx]), lambda u, v: u * v,
                    np.broadcast_to(x, R.shape).ravel()[idx], np.broadcast_to(yy, R.shape).ravel()[idx])


@pytest.mark.parametrize("method", ["infsup", "midrad"])
@pytest.mark.parametrize("sa,sb", [((3000, 6, 6), (3000, 6, 6)), ((3000, 6, 6), (6, 6)), ((600, 1, 6, 6), (1, 5, 6, 6)),
                                   ((6, 6), (3000, 6, 3))])
def test_large_matmul_matches_unsliced(method: str, sa: tuple[int, ...], sb: tuple[int, ...]) -> None:
    rng = np.random.default_rng(12)
    A = make_interval(rng, "unit", sa)
    B = make_interval(rng, "unit", sb)
    fn = iv._matmul_infsup if method == "infsup" else iv._matmul_midrad
    for a, b in ((A, B), (A, B.lo), (A.lo, B)):
        R = matmul(a, b, method=method)
        D = fn(a, b)
        assert R.shape == D.shape
        assert np.array_equal(R.lo, D.lo) and np.array_equal(R.hi, D.hi)


# ---------------------------------------------------------------------------- compiled kernels (numba)
from smap_core.arith import interval_kernels as ik  # noqa: E402

N_COMPILED = 6000  # above COMPILED_MIN_SIZE (4096): these operations run compiled


def _with_specials(rng: np.random.Generator, X: Interval) -> Interval:
    """``X`` with about 5% of its elements replaced by edge cases (flat arrays)."""
    specials = [(0.0, 0.0), (-0.0, 0.0), (0.0, np.inf), (-np.inf, 0.0), (-np.inf, np.inf), (1.0, np.inf),
                (-np.inf, -1.0), (5e-324, 5e-324), (-5e-324, 1e-310), (1e300, 1.7976931348623157e308),
                (-1.7976931348623157e308, -1e300), (2.0**20, 2.0**20), (-(2.0**20) - 1.0, 3.0),
                (np.pi / 2, np.pi / 2), (0.0, 7.0), (-3.5, 3.5), (2.0**-1022, 2.0**-1021)]
    lo, hi = X.lo.copy(), X.hi.copy()
    idx = rng.choice(lo.size, size=max(1, lo.size // 20), replace=False)
    pick = rng.integers(0, len(specials), idx.size)
    lo[idx] = [specials[k][0] for k in pick]
    hi[idx] = [specials[k][1] for k in pick]
    return Interval(lo, hi)


def _numpy_path(f: Callable[[], Interval], monkeypatch: pytest.MonkeyPatch) -> Interval:
    with monkeypatch.context() as m:
        m.setattr(iv, "COMPILED_MIN_SIZE", None)
        return f()


COMPILED_OPS: dict[str, Callable[[Interval, Interval, np.ndarray], Interval]] = {
    "add": lambda X, Y, y: X + Y, "sub": lambda X, Y, y: X - Y, "mul": lambda X, Y, y: X * Y,
    "div": lambda X, Y, y: X / Y, "add_float": lambda X, Y, y: X + y, "sub_float": lambda X, Y, y: X - y,
    "rsub_float": lambda X, Y, y: y - X, "mul_float": lambda X, Y, y: X * y, "rmul_float": lambda X, Y, y: y * X,
    "div_float": lambda X, Y, y: X / y, "rdiv_float": lambda X, Y, y: y / X,
    "add_scalar": lambda X, Y, y: X + float(y[0]), "rsub_scalar": lambda X, Y, y: float(y[0]) - X,
    "mul_scalar": lambda X, Y, y: X * float(y[0]), "div_scalar": lambda X, Y, y: X / float(y[0]),
    "rdiv_scalar": lambda X, Y, y: float(y[0]) / X, "mul_scalar_iv": lambda X, Y, y: Y[0] * X,
    "rmul_scalar_iv": lambda X, Y, y: X * Y[:1], "sub_scalar_iv": lambda X, Y, y: X - Y[0],
    "rsub_scalar_iv": lambda X, Y, y: Y[0] - X, "div_scalar_iv": lambda X, Y, y: X / Y[0],
    "rdiv_scalar_iv": lambda X, Y, y: Y[0] / X, "scalar_iv_times_float": lambda X, Y, y: Y[0] * y,
    "square": lambda X, Y, y: X.square(), "sin": lambda X, Y, y: X.sin(), "cos": lambda X, Y, y: X.cos(),
}
EXACT_OPS: dict[str, Callable[..., Any]] = {
    "add": lambda x, y: x + y, "sub": lambda x, y: x - y, "mul": lambda x, y: x * y, "div": lambda x, y: x / y,
    "square": lambda x: x * x, "sin": lambda x: x.sin(), "cos": lambda x: x.cos(),
}


def _compiled_inputs(seed: int, regime_a: str, regime_b: str) -> tuple[Interval, Interval, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = _with_specials(rng, make_interval(rng, regime_a, (N_COMPILED,)))
    Y = _with_specials(rng, make_interval(rng, regime_b, (N_COMPILED,)))
    with np.errstate(invalid="ignore"):
        y = sample_points(rng, Y, 1)[0]
    return X, Y, np.where(np.isnan(y), Y.lo, y)  # [-inf, inf] samples NaN; its lo is a float


@pytest.mark.parametrize("op", sorted(COMPILED_OPS))
@pytest.mark.parametrize("regime_a,regime_b", [("unit", "straddle"), ("huge", "tiny"), ("mixed", "degenerate"),
                                               ("wide", "huge"), ("tiny", "tiny"), ("straddle", "wide")])
def test_compiled_kernels_bit_identical_to_numpy(op: str, regime_a: str, regime_b: str,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled path computes the same operations: every bound equals the numpy one.

    Edge cases are mixed in: zeros of both signs, infinite bounds (``0 * inf`` corners,
    ``inf - inf``), subnormals, overflow, arguments beyond ``SIN_COS_MAX_ARG``.
    """
    X, Y, y = _compiled_inputs(zlib.crc32(f"{op}-{regime_a}-{regime_b}".encode()), regime_a, regime_b)
    f = COMPILED_OPS[op]
    calls: list[str] = []
    real = iv._compiled

    def spy(*args: Any) -> Any:
        r = real(*args)
        calls.append("compiled" if r is not None else "fallback")
        return r

    monkeypatch.setattr(iv, "_compiled", spy)
    with np.errstate(all="ignore"):
        R = f(X, Y, y)
        D = _numpy_path(lambda: f(X, Y, y), monkeypatch)
    assert calls and set(calls) == {"compiled"}, (op, calls)
    assert R.shape == D.shape
    if op in ("sin", "cos"):
        # the library sin/cos of numba and numpy are the same C functions here; where
        # another build gave other values, both results are checked enclosures anyway
        g = getattr(np, op)
        with np.errstate(invalid="ignore"):  # sin(inf) is NaN in both (and never used)
            same = (ik.library_values(op, X.lo) == g(X.lo)) & (ik.library_values(op, X.hi) == g(X.hi))
        same |= ~(np.isfinite(X.lo) & np.isfinite(X.hi))
        assert same.mean() > 0.5
        R, D = R[same], D[same]
    assert np.array_equal(R.lo, D.lo), op
    assert np.array_equal(R.hi, D.hi), op
    CASES[f"compiled_bits_{op}"] += R.size


@pytest.mark.parametrize("op", ["add", "sub", "mul", "div", "square", "sin", "cos"])
@given(seed=st.integers(0, 2**32 - 1), regime_a=st.sampled_from(REGIMES), regime_b=st.sampled_from(REGIMES))
@settings(max_examples=12, deadline=None)
def test_compiled_kernels_containment(op: str, seed: int, regime_a: str, regime_b: str) -> None:
    """Compiled results contain the exact value (arb) at random points, edge cases included."""
    _compiled_containment_body(op, seed, regime_a, regime_b)


@pytest.mark.slow
@pytest.mark.parametrize("op", ["add", "sub", "mul", "div", "square", "sin", "cos"])
@given(seed=st.integers(0, 2**32 - 1), regime_a=st.sampled_from(REGIMES), regime_b=st.sampled_from(REGIMES))
@settings(max_examples=150, deadline=None)
def test_compiled_kernels_containment_sweep(op: str, seed: int, regime_a: str, regime_b: str) -> None:
    _compiled_containment_body(op, seed, regime_a, regime_b)


def _compiled_containment_body(op: str, seed: int, regime_a: str, regime_b: str) -> None:
    X, Y, _ = _compiled_inputs(seed, regime_a, regime_b)
    rng = np.random.default_rng(seed + 1)
    if op == "div":
        Y = Interval(np.where(Y.contains_zero(), 1.0, Y.lo), np.where(Y.contains_zero(), 2.0, Y.hi))
    with np.errstate(all="ignore"):
        R = COMPILED_OPS[op](X, Y, Y.lo)
    idx = rng.choice(N_COMPILED, 3000, replace=False)
    with np.errstate(invalid="ignore"):
        x = sample_points(rng, X, 1)[0][idx]
        yv = sample_points(rng, Y, 1)[0][idx]
    known = (-1.0, 1.0) if op in ("sin", "cos") else (0.0, math.inf) if op == "square" else (-math.inf, math.inf)
    # points are reals: drop the inf/NaN samples of infinite bounds (their bounds are infinite
    # or, for sin/cos, [-1, 1]; test_compiled_kernels_special_values checks those)
    finite = np.isfinite(x) & np.isfinite(yv)
    Rs = Interval(R.lo[idx][finite], R.hi[idx][finite])
    if op in ("square", "sin", "cos"):
        assert_contains(f"compiled_{op}", Rs, EXACT_OPS[op], x[finite], known_range=known)
    else:
        assert_contains(f"compiled_{op}", Rs, EXACT_OPS[op], x[finite], yv[finite])


def test_compiled_kernels_special_values() -> None:
    """Hand-picked edge cases through the compiled path (one value repeated to 5000)."""
    def rep(lo: float, hi: float) -> Interval:
        return Interval(np.full(5000, lo), np.full(5000, hi))

    R = rep(0.0, 1.0) * rep(1.0, np.inf)
    assert (R.lo <= 0.0).all() and (R.hi == np.inf).all()
    R = rep(0.0, 0.0) * rep(-np.inf, np.inf)
    assert (R.lo <= 0.0).all() and (R.hi >= 0.0).all()
    R = rep(1e300, 1e300) * rep(1e300, 1e300)
    assert (R.hi == np.inf).all()
    R = rep(-np.inf, np.inf) + rep(1.0, 2.0)
    assert (R.lo == -np.inf).all() and (R.hi == np.inf).all()
    R = rep(1.0, 2.0) / rep(-1.0, 1.0)
    assert (R.lo == -np.inf).all() and (R.hi == np.inf).all()
    R = rep(1.0, 2.0) / 0.0
    assert (R.lo == -np.inf).all() and (R.hi == np.inf).all()
    R = rep(-1.0, 2.0).square()
    assert (R.lo == 0.0).all() and (R.hi >= 4.0).all()
    R = rep(0.0, 2 * np.pi).cos()
    assert (R.lo == -1.0).all() and (R.hi == 1.0).all()
    R = rep(1e30, 1e30).sin()
    assert (R.lo == -1.0).all() and (R.hi == 1.0).all()
    R = rep(0.0, np.pi).sin()
    assert (R.hi >= 1.0).all() and (R.lo <= 0.0).all() and (R.lo >= -1e-15).all()


@pytest.mark.parametrize("layout", ["strided", "readonly", "broadcast", "float32_operand"])
def test_compiled_kernels_fall_back_to_numpy(layout: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Operands the kernels do not take (views, read-only, broadcast) give the numpy result."""
    rng = np.random.default_rng(3)
    X = make_interval(rng, "unit", (2 * N_COMPILED,))
    Y = make_interval(rng, "straddle", (2 * N_COMPILED,))
    if layout == "strided":
        X, Y = X[::2], Y[::2]
    elif layout == "readonly":
        X.lo.setflags(write=False)
    elif layout == "broadcast":
        Y = Y[:1].reshape(1, 1)
        X = X.reshape(2, N_COMPILED)
    ops = {"mul": lambda: X * Y, "add": lambda: X + Y, "sin": lambda: X.sin(), "div": lambda: X / Y}
    if layout == "float32_operand":
        ops = {"mul": lambda: X * X.lo.astype(np.float32), "add": lambda: X + X.lo.astype(np.float32)}
    for name, f in ops.items():
        with np.errstate(all="ignore"):
            R = f()
            D = _numpy_path(f, monkeypatch)
        assert np.array_equal(R.lo, D.lo) and np.array_equal(R.hi, D.hi), (layout, name)


def test_compiled_kernels_round_only_through_rounding() -> None:
    """The kernels compose rounding's scalar forms; they hold no rounding formula themselves."""
    import ast

    tree = ast.parse(open(ik.__file__).read())
    names = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    names |= {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    assert not names & {"nextafter", "EPS", "ETA", "LIB_REL", "down_raw", "up_raw"}, names
    assert {"down1", "up1", "lib_down1", "lib_up1", "div_pi_down1", "div_pi_up1"} <= names
    consts = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, float)}
    assert not consts & {rnd.EPS, rnd.ETA, rnd.LIB_REL, rnd.LIB_ABS_TRIG}, consts


def test_compiled_kernels_threads_bit_identical(monkeypatch: pytest.MonkeyPatch) -> None:
    """Running in several slices (threads) changes no bit."""
    X, Y, y = _compiled_inputs(7, "mixed", "straddle")
    with np.errstate(all="ignore"):
        one = {k: COMPILED_OPS[k](X, Y, y) for k in ("mul", "sub", "div_float", "sin", "square")}
        monkeypatch.setattr(ik, "THREAD_MIN_SIZE", 1000)
        old = ik.get_threads()
        ik.set_threads(3)
        try:
            many = {k: COMPILED_OPS[k](X, Y, y) for k in one}
        finally:
            ik.set_threads(old)
    for k in one:
        assert np.array_equal(one[k].lo, many[k].lo) and np.array_equal(one[k].hi, many[k].hi), k
    with pytest.raises(ValueError, match="n >= 1"):
        ik.set_threads(0)


def _child_product(seed: int) -> tuple[np.ndarray, np.ndarray]:
    X, Y, _ = _compiled_inputs(seed, "unit", "straddle")
    R = X * Y
    return R.lo, R.hi


def test_compiled_kernels_threads_after_fork(monkeypatch: pytest.MonkeyPatch) -> None:
    """A process forked after the kernels ran in threads runs them too (fresh pool)."""
    import multiprocessing

    monkeypatch.setattr(ik, "THREAD_MIN_SIZE", 1000)
    old = ik.get_threads()
    ik.set_threads(2)
    try:
        lo, hi = _child_product(5)  # starts the parent's pool
        with multiprocessing.get_context("fork").Pool(1) as pool:
            clo, chi = pool.apply_async(_child_product, (5,)).get(timeout=120)
    finally:
        ik.set_threads(old)
    assert np.array_equal(lo, clo) and np.array_equal(hi, chi)


@pytest.mark.skipif(__import__("platform").machine() not in ("x86_64", "AMD64"), reason="x86-64 mnemonics")
def test_compiled_kernels_contain_no_fma() -> None:
    """No fused multiply-add in the machine code: ``fl(|x| 2^-52 + 2^-1074)`` and the
    other rounding formulas are evaluated as two roundings, as in numpy (which the
    bit-identity tests also show)."""
    import re

    import numba

    a = np.zeros(8)
    m3 = np.zeros((2, 3, 3))
    for loop, args in ((ik._add_vv, (a,) * 6), (ik._mul_vs, (a, a, 1.0, 1.0, a, a)), (ik._div_vv, (a,) * 6),
                       (ik._trig_v, (a, a, 0.5, a, a)), (ik._matmul_ii, (m3,) * 4 + (1e-16, 1e-300, m3, m3)),
                       (ik._matmul_if, (m3,) * 3 + (1e-16, 1e-300, m3, m3)), (ik._matmul_fi, (m3,) * 3 + (1e-16, 1e-300, m3, m3))):
        f = numba.njit(fastmath=False, nogil=True, error_model="numpy")(loop.py_func)  # as ik._jit, uncached
        f(*args)
        asm = "\n".join(f.inspect_asm().values())
        assert asm and not re.search(r"\bv?fn?m(add|sub)\w*", asm), loop.__name__


@pytest.mark.parametrize("n", [1, 5000])
def test_products_with_ints_beyond_2_53(n: int) -> None:
    """An int beyond 2^53 is not a float: the product must enclose the exact int product
    (regression: the two-corner point product used to take its lower neighbour only)."""
    X = Interval(np.full(n, -3.0), np.full(n, 2.0))
    for k in range(1, 120):
        x = 2**60 + 97 * k
        for R in (X * x, x * X, X * np.full(n, x, dtype=np.int64)):
            lo, hi = Fraction(float(np.ravel(R.lo)[-1])), Fraction(float(np.ravel(R.hi)[-1]))
            assert lo <= -3 * x and 2 * x <= hi


@pytest.mark.parametrize("kinds", ["ii", "if", "fi"])
@pytest.mark.parametrize("shapes", [((700, 3, 3), (700, 3, 3)), ((600, 6, 4), (4, 5)), ((3, 3), (900, 3, 6)),
                                    ((40, 1, 6, 6), (1, 30, 6, 6)), ((500, 3, 3), (500, 3, 1))])
@pytest.mark.parametrize("regimes", [("unit", "straddle"), ("huge", "tiny"), ("mixed", "wide")])
def test_compiled_matmul_bit_identical_to_numpy(kinds: str, shapes: tuple, regimes: tuple,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled inf-sup product: the numpy path's bits, edge cases included, every
    operand kind and broadcast layout (and the numpy path is the one the arb tests check)."""
    rng = np.random.default_rng(sum(map(ord, kinds + str(shapes) + str(regimes))))
    A = _with_specials(rng, make_interval(rng, regimes[0], (int(np.prod(shapes[0])),))).reshape(shapes[0])
    B = _with_specials(rng, make_interval(rng, regimes[1], (int(np.prod(shapes[1])),))).reshape(shapes[1])
    a = A if kinds[0] == "i" else np.where(np.isfinite(A.lo), A.lo, 1.5)
    b = B if kinds[1] == "i" else np.where(np.isfinite(B.hi), B.hi, -2.5)
    with np.errstate(all="ignore"):
        R = iv.matmul(a, b)
        assert iv._matmul_compiled(a, b, kinds[0] == "i", kinds[1] == "i") is not None  # the compiled path ran
        D = _numpy_path(lambda: iv.matmul(a, b), monkeypatch)
    assert R.shape == D.shape
    assert np.array_equal(R.lo, D.lo) and np.array_equal(R.hi, D.hi)
