"""Taylor models (smap_core.arith.taylor): enclosure against 50-digit mpmath, bounds, API.

The central property (Makino & Berz 2003): for every box ``[lo, hi]`` and point ``q``
in it, with ``x = (2q - lo - hi) / (hi - lo)`` the normalized point, the exact value
``f(q)`` lies in ``p(x) + I``, the polynomial evaluated *exactly* (mpmath, 50 digits,
from the float coefficients) plus the remainder; and ``f(q)`` lies in ``B(T)``.
"""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smap_core.arith import algebra as alg
from smap_core.errors import SmapError
from smap_core.arith.interval import Interval
from smap_core.arith.taylor import TMSpace, TaylorModel, variables

MP = mpmath.mp
MP.dps = 50


# ----------------------------------------------------------------- test functions
class MPNS:
    """mpmath namespace: the test functions run on mp numbers with this."""

    sin = staticmethod(mpmath.sin)
    cos = staticmethod(mpmath.cos)

    @staticmethod
    def mat(rows):
        return mpmath.matrix(rows)

    @staticmethod
    def mm(a, b):
        return a * b

    @staticmethod
    def entry(m, i, j):
        return m[i, j]

    @staticmethod
    def det(m):
        return mpmath.det(m)

    @staticmethod
    def total(items):
        return mpmath.fsum(items)


class GenNS:
    """Generic namespace (TaylorModel, Interval) through smap_core.arith.algebra."""

    sin = staticmethod(alg.sin)
    cos = staticmethod(alg.cos)

    @staticmethod
    def mat(rows):
        # Interval._stack does not broadcast float entries: give them the entries' shape
        shape = next(v.shape for r in rows for v in r if not isinstance(v, float))
        rows = [[np.full(shape, v) if isinstance(v, float) else v for v in r] for r in rows]
        return alg.stack([alg.stack(r, axis=-1) for r in rows], axis=-2)

    @staticmethod
    def mm(a, b):
        return a @ b

    @staticmethod
    def entry(m, i, j):
        return m[..., i, j]

    @staticmethod
    def total(items):
        return alg.stack(items, axis=-1).sum(axis=-1)

    @staticmethod
    def det(m):
        if isinstance(m, TaylorModel):
            return m.det()
        return _cofactor_det([[m[..., i, j] for j in range(m.shape[-1])] for i in range(m.shape[-2])])


def _cofactor_det(rows):
    if len(rows) == 1:
        return rows[0][0]
    total = None
    for j in range(len(rows)):
        minor = [r[:j] + r[j + 1 :] for r in rows[1:]]
        term = rows[0][j] * _cofactor_det(minor)
        total = term if total is None else (total + term if j % 2 == 0 else total - term)
    return total


def f_poly(q, ns):
    x, y = q[0], q[1 % len(q)]
    return (x + 2.0 * y) * (x - y) * x + 0.5 * y - 1.25


def f_high(q, ns):
    x, y = q[0], q[-1]
    return x * y * x * y * x - 0.5 * (y * y) * (y * y)  # degree 5: truncated into the remainder


def f_sum_all(q, ns):
    acc = q[0] * 0.75
    for j, v in enumerate(q[1:]):
        acc = acc * v - (j + 1.5) * v
    return acc


def f_powsum(q, ns):
    return ns.total([v**3 - 0.5 * v**2 for v in q]) + q[0] ** 4 - 2.0 * q[-1] ** 2


def f_trig(q, ns):
    x, y = q[0], q[1 % len(q)]
    return ns.sin(x) * ns.cos(y) + ns.cos(x + y * x)


def f_nested(q, ns):
    x, y = q[0], q[-1]
    return ns.sin(ns.sin(x) + 0.3 * ns.cos(y)) - ns.cos(x * y)


def f_pythagoras(q, ns):
    x = q[0] * 0.5 + q[-1]
    return ns.sin(x) * ns.sin(x) + ns.cos(x) * ns.cos(x) - 1.0


def _rz(t, ns):
    c, s = ns.cos(t), ns.sin(t)
    return ns.mat([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(t, ns):
    c, s = ns.cos(t), ns.sin(t)
    return ns.mat([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def f_rotations(q, ns):
    m = len(q)
    R = ns.mm(_rz(q[0], ns), _rx(q[1 % m], ns))
    R = ns.mm(R, _rz(q[2 % m], ns))
    R = ns.mm(R, _rx(q[3 % m], ns))
    return ns.entry(R, 0, 1) + 0.5 * ns.entry(R, 2, 2) - ns.entry(R, 1, 0)


def f_rot_norm(q, ns):
    """The squared norm of a row of a rotation product: 1, with heavy dependency."""
    m = len(q)
    R = ns.mm(_rz(q[0], ns), _rx(q[1 % m], ns))
    R = ns.mm(R, _rz(q[2 % m], ns))
    a, b, c = ns.entry(R, 1, 0), ns.entry(R, 1, 1), ns.entry(R, 1, 2)
    return a * a + b * b + c * c


def f_det4(q, ns):
    m = len(q)
    rows = []
    for i in range(4):
        row = []
        for j in range(4):
            v = ns.cos(q[(i + j) % m] + 0.3 * j) * ((i + 1.0) / (j + 2.0)) + ns.sin(q[i % m]) * 0.25
            row.append(v + 1.5 if i == j else v)
        rows.append(row)
    return ns.det(ns.mat(rows))


def f_div(q, ns):
    x, y = q[0], q[-1]
    return (x + 3.0) / (y * y + 2.0) - 1.0 / (2.5 + ns.sin(x))


FUNCS = {
    "poly": f_poly,
    "high": f_high,
    "sum_all": f_sum_all,
    "powsum": f_powsum,
    "trig": f_trig,
    "nested": f_nested,
    "pythagoras": f_pythagoras,
    "rotations": f_rotations,
    "rot_norm": f_rot_norm,
    "det4": f_det4,
    "div": f_div,
}
# Functions with strong dependency, where a Taylor model beats interval evaluation.
DEPENDENT = ["pythagoras", "rot_norm", "det4"]


# ----------------------------------------------------------------- helpers
def _mp_poly(coeffs, exps, x):
    """Exact (50-digit) value of sum_t c_t x^e_t from float coefficients."""
    total = mpmath.mpf(0)
    for c, e in zip(coeffs, exps):
        if c == 0.0:
            continue
        term = mpmath.mpf(float(c))
        for xj, ej in zip(x, e):
            if ej:
                term *= xj**ej
        total += term
    return total


def _normalized(q, lo, hi, var_axes):
    xs = []
    for j in var_axes:
        if hi[j] == lo[j]:
            xs.append(mpmath.mpf(0))
        else:
            xs.append((2 * mpmath.mpf(q[j]) - mpmath.mpf(lo[j]) - mpmath.mpf(hi[j])) / (mpmath.mpf(hi[j]) - mpmath.mpf(lo[j])))
    return xs


def check_enclosure(tm, fn, lo, hi, pts, var_axes):
    """Assert f(q) in p(x) + rem and f(q) in bound() for every box b and point q of box b.

    Returns the number of checked cases.  ``tm`` has shape (B,), ``lo``/``hi`` (B, m),
    ``pts`` (B, S, m).
    """
    b = tm.bound()
    exps = tm.space.exponents.tolist()
    count = 0
    for i in range(lo.shape[0]):
        for q in pts[i]:
            fq = fn([mpmath.mpf(float(v)) for v in q], MPNS)
            x = _normalized(q, lo[i], hi[i], var_axes)
            x += [mpmath.mpf(0)] * (tm.space.nvars - len(x))
            p = _mp_poly(tm.coeffs[:, i], exps, x)
            d = fq - p
            assert tm.rem.lo[i] <= d <= tm.rem.hi[i], (
                f"box {i}: f(q) - p(x) = {mpmath.nstr(d, 8)} not in remainder [{tm.rem.lo[i]}, {tm.rem.hi[i]}]"
            )
            assert b.lo[i] <= fq <= b.hi[i], f"box {i}: f(q) = {mpmath.nstr(fq, 8)} not in bound [{b.lo[i]}, {b.hi[i]}]"
            count += 1
    return count


def naive_bound(tm):
    """Interval evaluation of the monomials of the model: x_j in [-1, 1], x^e with even e in [0, 1]."""
    sp = tm.space
    even = np.all(sp.exponents % 2 == 0, axis=1)
    acc = Interval._make(tm.coeffs[0], tm.coeffs[0]) + tm.rem
    for t in range(1, sp.size):
        mono = Interval._make(np.array(0.0 if even[t] else -1.0), np.array(1.0))
        acc = acc + mono * tm.coeffs[t]
    return acc


@st.composite
def boxes(draw, nvars=st.integers(1, 6), order=st.integers(1, 3), batch=4, samples=6, radius_max=0.6):
    n = draw(nvars)
    k = draw(order)
    kind = draw(st.sampled_from(["wide", "small", "degenerate", "mixed", "large_center"]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    center = rng.uniform(-3.0, 3.0, size=(batch, n))
    if kind == "large_center":
        center = center * 1e3
    rad = {
        "wide": rng.uniform(0.0, radius_max, size=(batch, n)),
        "small": rng.uniform(0.0, 1e-3, size=(batch, n)),
        "degenerate": np.zeros((batch, n)),
        "mixed": rng.uniform(0.0, radius_max, size=(batch, n)) * (rng.random((batch, n)) < 0.6),
        "large_center": rng.uniform(0.0, 0.05, size=(batch, n)),
    }[kind]
    lo, hi = center - rad, center + rad
    u = rng.random((batch, samples, n))
    u[:, 0] = 0.0  # a vertex
    u[:, 1] = 1.0  # the opposite vertex
    pts = np.clip(lo[:, None] + u * (hi - lo)[:, None], lo[:, None], hi[:, None])
    return TMSpace(n, k), lo, hi, pts


def _tm_coords(space, lo, hi, var_axes=None):
    q = variables(space, lo, hi, var_axes=var_axes)
    return [q[..., j] for j in range(lo.shape[-1])]


def _iv_coords(lo, hi):
    return [Interval(lo[..., j], hi[..., j]) for j in range(lo.shape[-1])]


SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ----------------------------------------------------------------- enclosure
@pytest.mark.parametrize("name", list(FUNCS))
@SETTINGS
@given(data=boxes())
def test_enclosure(name, data):
    space, lo, hi, pts = data
    fn = FUNCS[name]
    tm = fn(_tm_coords(space, lo, hi), GenNS)
    assert isinstance(tm, TaylorModel) and tm.shape == (lo.shape[0],)
    check_enclosure(tm, fn, lo, hi, pts, list(range(space.nvars)))


@pytest.mark.parametrize("name", list(FUNCS))
@SETTINGS
@given(data=boxes())
def test_bound_not_wider_than_monomial_intervals(name, data):
    space, lo, hi, _ = data
    tm = FUNCS[name](_tm_coords(space, lo, hi), GenNS)
    b, nb = tm.bound(), naive_bound(tm)
    slack = 1e-12 * (np.abs(nb.lo) + np.abs(nb.hi)) + 1e-300
    assert np.all(b.lo >= nb.lo - slack) and np.all(b.hi <= nb.hi + slack)


@pytest.mark.parametrize("name", DEPENDENT)
@SETTINGS
@given(data=boxes(order=st.integers(2, 3), radius_max=0.25))
def test_bound_not_wider_than_interval_evaluation(name, data):
    """On dependent expressions and boxes of radius <= 0.25 the model beats plain IA."""
    space, lo, hi, _ = data
    fn = FUNCS[name]
    b = fn(_tm_coords(space, lo, hi), GenNS).bound()
    ia = fn(_iv_coords(lo, hi), GenNS)
    assert np.all(rnd_width(b) <= rnd_width(ia) * (1 + 1e-9) + 1e-12)


def rnd_width(iv):
    return iv.hi - iv.lo


@SETTINGS
@given(data=boxes(nvars=st.integers(2, 6)), split=st.integers(1, 5))
def test_enclosure_with_held_and_interval_coordinates(data, split):
    """Coordinates beyond var_axes are constants (lo == hi) or plain intervals in the remainder."""
    space, lo, hi, pts = data
    m = lo.shape[1]
    var_axes = list(range(m))[::-1][: min(split, m - 1)]  # a reversed subset: x_v <-> coordinate
    hi = hi.copy()
    hi[0] = np.where(np.isin(np.arange(m), var_axes), hi[0], lo[0])  # box 0: held coordinates
    pts = np.clip(pts, lo[:, None], hi[:, None])
    for name in ("trig", "poly", "rotations"):
        fn = FUNCS[name]
        tm = fn(_tm_coords(space, lo, hi, var_axes), GenNS)
        check_enclosure(tm, fn, lo, hi, pts, var_axes)


@pytest.mark.parametrize("batch", [(), (1,), (3, 1, 2)])
def test_batch_shapes(batch):
    space = TMSpace(3, 3)
    rng = np.random.default_rng(len(batch))
    lo = rng.uniform(-2, 2, size=batch + (3,))
    hi = lo + rng.uniform(0, 0.3, size=batch + (3,))
    pts = lo[..., None, :] + rng.random(batch + (4, 3)) * (hi - lo)[..., None, :]
    for name in ("trig", "rotations", "det4", "powsum"):
        fn = FUNCS[name]
        tm = fn(_tm_coords(space, lo, hi), GenNS)
        assert tm.shape == batch
        check_enclosure(tm.reshape(-1), fn, lo.reshape(-1, 3), hi.reshape(-1, 3), pts.reshape(-1, 4, 3), [0, 1, 2])


@pytest.mark.parametrize("k", [1, 2, 3])
def test_huge_magnitudes_and_cancellation(k):
    """Rounding of the coefficients matters here; a model without the sweep fails."""
    space = TMSpace(2, k)
    lo = np.array([[1e8 - 1e-3, -1e-9], [-1e15, 1e-300], [0.1, 3.0]])
    hi = np.array([[1e8 + 1e-3, 1e-9], [-1e15 + 1.0, 2e-300], [0.1 + 2**-40, 3.0 + 1e-6]])
    rng = np.random.default_rng(1)
    pts = lo[:, None] + rng.random((3, 6, 2)) * (hi - lo)[:, None]

    def fn(q, ns):
        x, y = q
        return (x + 1e16) * (x - 1e16) - x * x + y * x * 3.0 + ns.sin(x) * ns.cos(y)

    tm = fn(_tm_coords(space, lo, hi), GenNS)
    check_enclosure(tm, fn, lo, hi, pts, [0, 1])


def test_checker_detects_a_missing_remainder():
    """Sanity of the test oracle: dropping the remainder of sin must be caught."""
    space = TMSpace(1, 1)
    lo, hi = np.array([[0.0]]), np.array([[1.0]])
    tm = variables(space, lo, hi)[..., 0].sin()
    bad = TaylorModel._make(space, tm.coeffs, np.zeros(1), np.zeros(1))
    pts = np.array([[[0.0], [0.3], [1.0]]])
    with pytest.raises(AssertionError):
        check_enclosure(bad, lambda q, ns: ns.sin(q[0]), lo, hi, pts, [0])


# ----------------------------------------------------------------- operations
@pytest.mark.parametrize("k", [1, 3])
def test_mixed_operands_and_broadcasting(k):
    space = TMSpace(3, k)
    lo = np.array([[0.1, -0.5, 1.0], [1.0, 2.0, -2.0]])
    hi = lo + np.array([[0.2, 0.1, 0.0], [0.05, 0.3, 0.4]])
    q = variables(space, lo, hi)
    f = np.array([[[1.5]], [[-2.0]], [[0.25]]])  # shape (3, 1, 1) against q of shape (2, 3)
    iv = Interval(np.array(-0.1), np.array(0.2))
    exprs = {
        "ndarray + tm": (f + q, lambda v, ff: ff + v),
        "tm - ndarray": (q - f, lambda v, ff: v - ff),
        "ndarray * tm": (f * q, lambda v, ff: ff * v),
        "ndarray / tm": (f / (q + 10.0), lambda v, ff: ff / (v + 10)),
        "tm / ndarray": (q / f, lambda v, ff: v / ff),
    }
    rng = np.random.default_rng(0)
    for name, (tm, exact) in exprs.items():
        assert isinstance(tm, TaylorModel), name
        assert tm.shape == (3, 2, 3), (name, tm.shape)
        b = tm.bound()
        for _ in range(5):
            qq = lo + rng.random(lo.shape) * (hi - lo)
            for idx in np.ndindex(3, 2, 3):
                v = exact(mpmath.mpf(float(qq[idx[1:]])), mpmath.mpf(float(f[idx[0], 0, 0])))
                assert b.lo[idx] <= v <= b.hi[idx], name
    t = q * iv + iv - iv * 2.0
    assert t.shape == (2, 3)
    b = t.bound()
    for qq in (lo, hi):
        for s in (-0.1, 0.2):
            v = qq * s + (-0.1) - 0.2 * 2.0
            assert np.all(b.lo <= v)
            assert np.all(b.hi >= qq * 0.2 + 0.2 + 0.1 * 2)


def test_indexing_matches_numpy():
    space = TMSpace(2, 2)
    lo = np.arange(24.0).reshape(2, 3, 4) * 0.1
    hi = lo + 0.05
    rng = np.random.default_rng(0)
    tm = TaylorModel._make(space, rng.normal(size=(space.size, 2, 3, 4)), -np.ones((2, 3, 4)), np.ones((2, 3, 4)))
    ref = np.moveaxis(tm.coeffs, 0, -1)
    for index in [
        (0,),
        (Ellipsis, 1),
        (slice(None), None, 2),
        (Ellipsis, [0, 2]),
        ([1, 0], slice(None), [3, 1]),  # separated advanced indices: numpy moves them first
        (1, [0, 2], [3, 1]),
        (Ellipsis, 1, np.array([[0, 1], [2, 3]])),
        (None, Ellipsis, None),
    ]:
        got = tm[index]
        want = ref[index + (slice(None),) if Ellipsis in index else index + (Ellipsis, slice(None))]
        np.testing.assert_array_equal(got.coeffs, np.moveaxis(want, -1, 0))
        assert got.rem.shape == got.shape
    np.testing.assert_array_equal(tm.swapaxes(0, -1).coeffs, np.swapaxes(tm.coeffs, 1, 3))
    assert tm.swapaxes(-1, -2).shape == (2, 4, 3)
    s = TaylorModel._stack([tm[0], 1.5, np.zeros((3, 4))], axis=-1)
    assert s.shape == (3, 4, 3)
    np.testing.assert_array_equal(s.coeffs[0, ..., 1], 1.5)
    np.testing.assert_array_equal(s.coeffs[1:, ..., 1], 0.0)
    c = TaylorModel._concatenate([tm, np.ones((2, 3, 1))], axis=-1)
    assert c.shape == (2, 3, 5)
    assert alg.stack([tm[0, 0], tm[1, 0]], axis=0).shape == (2, 4)


def test_matmul_variants_agree():
    space = TMSpace(2, 3)
    rng = np.random.default_rng(3)
    lo = rng.uniform(-1, 1, size=(5, 2))
    hi = lo + 0.1
    q = variables(space, lo, hi)
    A = GenNS.mat([[q[..., 0], q[..., 1] * q[..., 0], 1.0], [q[..., 1].sin(), 2.0, q[..., 0]]])  # (5, 2, 3)
    F = rng.normal(size=(3, 4))
    B = TaylorModel.constant(space, F) + 0.0 * q[..., 0, None, None]
    for prod in (A @ F, A @ B, (F.T @ A.swapaxes(-1, -2)).swapaxes(-1, -2)):
        assert prod.shape == (5, 2, 4)
        b = prod.bound()
        for i in range(5):
            for _ in range(3):
                qq = lo[i] + rng.random(2) * 0.1
                x, y = (mpmath.mpf(float(v)) for v in qq)
                Am = mpmath.matrix([[x, y * x, 1], [mpmath.sin(y), 2, x]])
                P = Am * mpmath.matrix(F.tolist())
                for r in range(2):
                    for c in range(4):
                        assert b.lo[i, r, c] <= P[r, c] <= b.hi[i, r, c]


@pytest.mark.parametrize("d", [1, 2, 3, 5, 6])
def test_det_sizes(d):
    space = TMSpace(2, 2)
    rng = np.random.default_rng(d)
    lo = rng.uniform(-1, 1, size=(2, 2))
    hi = lo + 0.05
    q = variables(space, lo, hi)
    W = rng.normal(size=(d, d))
    M = W + q[..., 0, None, None].cos() * np.eye(d) + q[..., 1, None, None] * W.T  # (2, d, d)
    D = M.det()
    assert D.shape == (2,)
    b = D.bound()
    for i in range(2):
        for _ in range(4):
            x, y = lo[i] + rng.random(2) * 0.05
            Mm = mpmath.matrix(W.tolist()) + mpmath.cos(mpmath.mpf(float(x))) * mpmath.eye(d)
            Mm += mpmath.mpf(float(y)) * mpmath.matrix(W.T.tolist())
            v = mpmath.det(Mm)
            assert b.lo[i] <= v <= b.hi[i]


def test_reciprocal_with_zero_in_range():
    space = TMSpace(1, 3)
    q = variables(space, np.array([[-1.0], [1.0]]), np.array([[1.0], [2.0]]))[..., 0]
    r = q.reciprocal()
    assert r.bound().lo[0] == -np.inf and r.bound().hi[0] == np.inf
    assert np.isfinite(r.bound().lo[1]) and r.bound().lo[1] <= 0.5 and r.bound().hi[1] >= 1.0
    assert np.isinf((r * q + 1.0).bound().hi[0])  # the unknown propagates, no NaN
    with pytest.raises(SmapError, match="contains 0"):
        q.reciprocal(on_zero="raise")


def test_public_constructor_validates():
    sp = TMSpace(2, 2)
    ok = TaylorModel(np.zeros((6, 3)), Interval(np.zeros(3), np.ones(3)), sp)
    assert ok.shape == (3,) and ok.ndim == 1 and len(ok) == 3
    with pytest.raises(SmapError, match="coeffs"):
        TaylorModel(np.zeros((5, 3)), Interval(np.zeros(3), np.ones(3)), sp)
    with pytest.raises(SmapError, match="rem"):
        TaylorModel(np.zeros((6, 3)), Interval(np.zeros(2), np.ones(2)), sp)
    with pytest.raises(SmapError, match="finite"):
        TaylorModel(np.full((6, 3), np.nan), Interval(np.zeros(3), np.ones(3)), sp)


def test_space_tables_and_errors():
    sp = TMSpace(5, 3)
    assert sp is TMSpace(5, 3) and sp.size == math.comb(8, 3)
    assert np.array_equal(TMSpace(5, 2).exponents, sp.exponents[: TMSpace(5, 2).size])  # prefix
    assert sp.exponents[1 + 3].tolist() == [0, 0, 0, 1, 0]
    with pytest.raises(SmapError):
        TMSpace(2, 0)
    with pytest.raises(SmapError, match="lo <= hi"):
        variables(sp, np.array([1.0]), np.array([0.0]))
    with pytest.raises(SmapError, match="var_axes"):
        variables(sp, np.zeros((2, 7)), np.ones((2, 7)))
    q = variables(sp, np.zeros(5), np.ones(5))
    with pytest.raises(SmapError, match="TMSpace"):
        q + variables(TMSpace(5, 2), np.zeros(5), np.ones(5))
    with pytest.raises(SmapError, match=r"\(\.\.\., m, k\)"):
        q[..., None] @ q[..., None]
    t = q[0] ** 4
    assert t.truncate(3) is t and t.truncate(1).space is TMSpace(5, 1)
    b1, b3 = t.truncate(1).bound(), t.bound()
    assert b1.lo <= b3.lo and b1.hi >= b3.hi


def test_no_variables():
    """nvars = 0 (every coordinate held or a plain interval): constants plus remainders."""
    space = TMSpace(0, 3)
    lo = np.array([[0.1, 0.2, -1.0], [0.5, 0.5, 2.0]])
    hi = np.array([[0.3, 0.2, -0.5], [0.5, 0.5, 2.0]])
    rng = np.random.default_rng(5)
    pts = np.clip(lo[:, None] + rng.random((2, 5, 3)) * (hi - lo)[:, None], lo[:, None], hi[:, None])
    for name in ("trig", "det4", "div", "rotations"):
        fn = FUNCS[name]
        check_enclosure(fn(_tm_coords(space, lo, hi, []), GenNS), fn, lo, hi, pts, [])


def test_affine_fast_path_matches_general_path():
    space = TMSpace(3, 3)
    lo = np.array([[0.3, -1.0, 2.0]])
    hi = lo + 0.2
    q = variables(space, lo, hi)
    fast = q.sin()  # affine in one variable per element: fast path
    slow = (q + 0.0 * q[..., :1] * q[..., :1]).sin()  # a zero quadratic term forces the general path
    np.testing.assert_allclose(fast.coeffs, slow.coeffs, atol=1e-12)
    assert np.all(fast.rem.hi <= slow.rem.hi * 1.5 + 1e-15)


# ----------------------------------------------------------------- fast kernels
def _exact_abs_sums(sp, c):
    """Exact (mpmath) degree sums of |c_t| and their total, element by element: (k + 2, *s)."""
    out = np.empty((sp.order + 2,) + c.shape[1:], dtype=object)
    for idx in np.ndindex(*c.shape[1:]):
        col = [mpmath.mpf(float(abs(v))) for v in c[(slice(None),) + idx]]
        for d in range(sp.order + 1):
            out[(d,) + idx] = mpmath.fsum(col[t] for t in range(sp.size) if sp.degree[t] == d)
        out[(sp.order + 1,) + idx] = mpmath.fsum(col)
    return out


def _assert_bounds_sums(sp, D, norm, c):
    ex = _exact_abs_sums(sp, np.asarray(np.broadcast_to(c, c.shape)))
    for idx in np.ndindex(*ex.shape):
        got = D[idx] if idx[0] <= sp.order else norm[idx[1:]]
        assert got >= ex[idx], (idx, got, ex[idx])


@pytest.mark.parametrize("n,k", [(0, 1), (2, 1), (0, 2), (1, 2), (5, 2)])
def test_low_order_product_kernels_match_pair_kernel(n, k):
    """Explicit order <= 2 products (numpy and fused) = the pair kernel; raw sums bound |c|."""
    from smap_core.arith import taylor_space as tsp
    from smap_core.arith.taylor import _lift

    sp = TMSpace(n, k)
    rng = np.random.default_rng(10 * n + k)
    for sa, sb in [((7, 3), (1, 3)), ((4, 1, 5), (4, 3, 1)), ((), ()), ((2, 1, 3, 2), (3, 1)), ((3,), (2, 1))]:
        shape = np.broadcast_shapes(sa, sb)
        a = _lift(rng.normal(size=(sp.size,) + sa) * 10.0 ** rng.integers(-5, 5), len(shape))
        b = _lift(rng.normal(size=(sp.size,) + sb), len(shape))
        ref = tsp.mul_coeffs(sp, a, b, shape).reshape((sp.size,) + shape)
        low = tsp.mul_coeffs_low(sp, a, b)
        tol = 4 * sp.mul_terms * 2.0**-53 * np.abs(a).max() * np.abs(b).max()  # different summation order
        np.testing.assert_allclose(low, ref, rtol=0, atol=tol)
        c, S = tsp.mul_low_fused(sp, a, b, shape)
        np.testing.assert_array_equal(c, low)  # the same formulas in the same order
        for i, x in enumerate((a, b, c)):
            D, norm = tsp.raw_summary(sp, S[i])
            _assert_bounds_sums(sp, D, norm, np.broadcast_to(x, (sp.size,) + shape))
        c2, S2 = tsp.add_fused(sp, a, b, shape, -1.0)
        np.testing.assert_array_equal(c2, a - b)
        _assert_bounds_sums(sp, *tsp.raw_summary(sp, S2), c2)
        _assert_bounds_sums(sp, *tsp.summary(sp, c2[(slice(None),) + (slice(None, None, -1),) * len(shape)]),
                            c2[(slice(None),) + (slice(None, None, -1),) * len(shape)])


def test_ub_expr_bounds_exact_expressions():
    """ub_expr: sums of products of nonnegative floats, subnormal and huge values included."""
    from fractions import Fraction

    from smap_core.arith.taylor_space import ub_expr

    rng = np.random.default_rng(3)
    for scale in (1.0, 1e-300, 1e-320, 1e300):
        x = rng.random((4, 200)) * scale
        g = 2.0**-50
        with np.errstate(over="ignore", under="ignore"):
            v = x[0] * x[1] + x[2] * (x[3] + x[0]) + (x[1] * x[2]) * g
        ub = ub_expr(v, 4, 3)
        for i in range(200):
            f = [Fraction(float(t)) for t in x[:, i]]
            exact = f[0] * f[1] + f[2] * (f[3] + f[0]) + (f[1] * f[2]) * Fraction(g)
            assert ub[i] == np.inf or Fraction(float(ub[i])) >= exact, (scale, i)


@pytest.mark.parametrize("fused", [True, False])
def test_numpy_and_fused_paths_agree_and_enclose(fused, monkeypatch):
    """The numba kernels and the numpy fallback: same coefficients, both enclose (order 1, 2)."""
    from smap_core.arith import taylor_space as tsp

    rng = np.random.default_rng(7)
    for k in (1, 2):
        space = TMSpace(3, k)
        lo = rng.uniform(-2, 2, size=(5, 3))
        hi = lo + rng.uniform(0, 0.4, size=(5, 3))
        pts = lo[:, None] + rng.random((5, 4, 3)) * (hi - lo)[:, None]
        for name in ("trig", "rotations", "det4", "powsum"):
            monkeypatch.setattr(tsp, "HAVE_NUMBA", fused)
            tm = FUNCS[name](_tm_coords(space, lo, hi), GenNS)
            monkeypatch.setattr(tsp, "HAVE_NUMBA", not fused)
            other = FUNCS[name](_tm_coords(space, lo, hi), GenNS)
            np.testing.assert_allclose(tm.coeffs, other.coeffs, rtol=1e-12, atol=1e-12)
            check_enclosure(tm, FUNCS[name], lo, hi, pts, [0, 1, 2])


def test_derived_summaries_bound_the_coefficients():
    """Summaries passed on without a pass (index, swap, negate, float ops, stack) stay upper bounds."""
    from smap_core.arith.taylor import _summary

    sp = TMSpace(3, 2)
    rng = np.random.default_rng(5)
    lo = rng.uniform(-1, 1, size=(4, 3))
    q = variables(sp, lo, lo + 0.3)
    base = q[:, :, None] * q[:, None, :]  # (4, 3, 3), summary known from the product
    f = rng.normal(size=(3, 3)) * 1e3
    cases = [
        base[:, 0],
        base[..., [2, 0], 1:],
        base.swapaxes(-1, -2),
        -base,
        base + 2.5,
        base * f,
        base * -0.0,
        TaylorModel._stack([base[:, 0, 0], 1.5, base[:, 1, 2]], axis=-1),
        TaylorModel._concatenate([base, np.ones((4, 3, 1)), base[..., :1]], axis=-1),
    ]
    for t in cases:
        D, norm = _summary(t)
        _assert_bounds_sums(sp, D, norm, t.coeffs)


def test_stack_and_concatenate_mixed_items():
    space = TMSpace(2, 2)
    q = variables(space, np.zeros((4, 2)), np.ones((4, 2)))
    a, b = q * q, q[:, 0] * q[:, 1]
    st = TaylorModel._stack([a[:, 0], b, 2.0], axis=-1)
    ref = [a[:, 0], b, TaylorModel.constant(space, np.full(4, 2.0))]
    np.testing.assert_array_equal(st.coeffs, np.stack([r.coeffs for r in ref], axis=-1))
    np.testing.assert_array_equal(st.rem.hi, np.stack([r.rem.hi for r in ref], axis=-1))
    st0 = TaylorModel._stack([q[0], np.array([1.0, 2.0])], axis=0)  # (2,) items -> (2, 2)
    assert st0.shape == (2, 2) and st0.coeffs[0, 1].tolist() == [1.0, 2.0]
    ct = TaylorModel._concatenate([a, np.ones((4, 1)), q], axis=1)
    assert ct.shape == (4, 5)
    np.testing.assert_array_equal(ct.coeffs[:, :, 2:3], TaylorModel.constant(space, np.ones((4, 1))).coeffs)
    np.testing.assert_array_equal(ct.rem.lo[:, 3:], q.rem.lo)
    with pytest.raises(SmapError):
        TaylorModel._concatenate([a, np.ones(4)], axis=0)


# ----------------------------------------------------------------- long sweep
@pytest.mark.slow
@pytest.mark.parametrize("name", list(FUNCS))
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=boxes(batch=4, samples=8))
def test_enclosure_sweep(name, data):
    space, lo, hi, pts = data
    fn = FUNCS[name]
    check_enclosure(fn(_tm_coords(space, lo, hi), GenNS), fn, lo, hi, pts, list(range(space.nvars)))
