"""Tests of smap_core.arith.rounding: directed bounds, library-function margins, error-bounded sums.

The oracle is python-flint's ``arb`` (rigorous ball arithmetic, 200 bits) and exact
``fractions.Fraction`` sums; a comparison counts only when arb proves it.
"""

from __future__ import annotations

import functools
import math
from fractions import Fraction

import flint
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smap_core.arith import rounding as rnd

flint.ctx.prec = 200

SPECIAL = np.array(
    [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, -2.2250738585072014e-308, 1.0, -1.0,
     1e-310, -1e-310, 2.0**-970, 2.0**-969, 2.0**-971, 1.7976931348623157e308, -1.7976931348623157e308,
     0.1, -0.1, 2.0**52, 2.0**53 + 2.0, 3.0, 0.5]
)


def _random_floats(rng: np.random.Generator, n: int) -> np.ndarray:
    """Floats of every magnitude, both signs, subnormals included."""
    bits = rng.integers(0, 2**63 - 2**52, size=n, dtype=np.int64)  # below the inf/NaN exponent
    x = bits.view(np.float64)
    return np.where(rng.random(n) < 0.5, -x, x)


def _ulp_neighbours(x: np.ndarray, k: int, direction: float) -> np.ndarray:
    for _ in range(k):
        x = np.nextafter(x, direction)
    return x


@given(seed=st.integers(0, 2**32 - 1))
@settings(max_examples=20, deadline=None)
def test_down_up_move_one_or_two_ulps(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = np.concatenate([_random_floats(rng, 5000), SPECIAL])
    with np.errstate(over="ignore"):
        d = rnd.down(x)
        u = rnd.up(x)
        assert (d < x).all() and (u > x).all()
        # 1-2 ulps where ETA is far below an ulp; below that, by at most twice |x| 2^-52 + ETA
        big = np.abs(x) >= 2.0**-850
        assert (d[big] >= _ulp_neighbours(x[big], 2, -np.inf)).all()
        assert (u[big] <= _ulp_neighbours(x[big], 2, np.inf)).all()
        small = ~big
        assert (d[small] >= x[small] - 2 * (np.abs(x[small]) * rnd.EPS + rnd.ETA)).all()
        assert (u[small] <= x[small] + 2 * (np.abs(x[small]) * rnd.EPS + rnd.ETA)).all()
        assert (rnd.next_down(x) == np.nextafter(x, -np.inf)).all()
        assert (rnd.next_up(x) == np.nextafter(x, np.inf)).all()


def test_down_up_special_values() -> None:
    assert rnd.down(np.inf) <= rnd.MAX  # NaN-safe: inf - inf -> -inf, a valid lower bound
    assert rnd.up(-np.inf) >= -rnd.MAX
    assert rnd.down(-np.inf) == -np.inf and rnd.up(np.inf) == np.inf
    assert rnd.down(np.nan) == -np.inf and rnd.up(np.nan) == np.inf
    assert rnd.down(0.0) < 0.0 < rnd.up(0.0)
    assert np.asarray(rnd.down(2.0)).shape == ()
    assert rnd.down(np.zeros((2, 3))).shape == (2, 3)


def _check_bounds_arb(lo: np.ndarray, hi: np.ndarray, exact: list) -> int:
    """Count cases; assert that arb proves lo <= exact <= hi (infinite bounds are trivial)."""
    n = 0
    for lo_i, hi_i, v in zip(lo.tolist(), hi.tolist(), exact):
        if lo_i != -math.inf:
            assert flint.arb(lo_i) <= v, (lo_i, v)
        if hi_i != math.inf:
            assert v <= flint.arb(hi_i), (hi_i, v)
        n += 1
    return n


@pytest.mark.parametrize("op", ["add", "sub", "mul", "div", "sqrt"])
@given(seed=st.integers(0, 2**32 - 1))
@settings(max_examples=10, deadline=None)
def test_rounded_basic_operations(op: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 2000
    a = _random_floats(rng, n)
    b = _random_floats(rng, n)
    if op == "sqrt":
        a = np.abs(a)
    if op == "div":
        b = np.where(b == 0.0, 1.0, b)
    fa = {"add": rnd.add_down, "sub": rnd.sub_down, "mul": rnd.mul_down, "div": rnd.div_down}
    fb = {"add": rnd.add_up, "sub": rnd.sub_up, "mul": rnd.mul_up, "div": rnd.div_up}
    with np.errstate(all="ignore"):
        if op == "sqrt":
            lo, hi = rnd.sqrt_down(a), rnd.sqrt_up(a)
            exact = [flint.arb(x).sqrt() for x in a.tolist()]
        else:
            lo, hi = fa[op](a, b), fb[op](a, b)
            py = {"add": lambda x, y: x + y, "sub": lambda x, y: x - y,
                  "mul": lambda x, y: x * y, "div": lambda x, y: x / y}[op]
            exact = [py(flint.arb(x), flint.arb(y)) for x, y in zip(a.tolist(), b.tolist())]
    _check_bounds_arb(lo, hi, exact)


@pytest.mark.parametrize("fname", ["sin", "cos", "exp"])
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-300, 1e-8, 1.0, 10.0, 1e3, 1e6]))
@settings(max_examples=25, deadline=None)
def test_library_margins_cover_numpy(fname: str, seed: int, scale: float) -> None:
    """np.sin/cos/exp widened by lib_down/lib_up contain the exact value (arb)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, 4000) * scale
    if fname == "exp":
        x = np.clip(x, -700.0, 700.0)
    else:
        x = x[np.abs(x) <= rnd.SIN_COS_MAX_ARG]
        # near multiples of pi/2 the results are tiny: the hardest cases for the margin
        k = np.round(x / (np.pi / 2))
        x = np.concatenate([x, k * (np.pi / 2), np.nextafter(k * (np.pi / 2), np.inf)])
    f = getattr(np, fname)
    margin = rnd.LIB_ABS_EXP if fname == "exp" else rnd.LIB_ABS_TRIG
    with np.errstate(all="ignore"):
        y = f(x)
        lo, hi = rnd.lib_down(y, margin), rnd.lib_up(y, margin)
    exact = [getattr(flint.arb(v), fname)() for v in x.tolist()]
    _check_bounds_arb(lo, hi, exact)


@given(seed=st.integers(0, 2**32 - 1), shift=st.sampled_from([0.0, 0.5]),
       scale=st.sampled_from([1e-300, 1e-3, 1.0, 1e3, 2.0**20]))
@settings(max_examples=20, deadline=None)
def test_div_pi_bounds(seed: int, shift: float, scale: float) -> None:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, 3000) * scale
    lo, hi = rnd.div_pi_down(x, shift), rnd.div_pi_up(x, shift)
    pi = flint.arb.pi()
    exact = [flint.arb(v) / pi - shift for v in x.tolist()]
    _check_bounds_arb(lo, hi, exact)


def _exact_sum(row: np.ndarray) -> Fraction:
    return sum((Fraction(v) for v in row.tolist()), Fraction(0))


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 300), kind=st.sampled_from(["normal", "cancel", "wild"]))
@settings(max_examples=60, deadline=None)
def test_sum_bounds_contain_exact_sum(seed: int, n: int, kind: str) -> None:
    rng = np.random.default_rng(seed)
    if kind == "normal":
        x = rng.standard_normal((8, n))
    elif kind == "cancel":
        base = rng.standard_normal((8, n)) * 1e16
        x = np.concatenate([base, -base + rng.standard_normal((8, n))], axis=1)
    else:
        x = rng.standard_normal((8, n)) * 10.0 ** rng.uniform(-300, 300, (8, n))
    for axis in (1, -1):
        lo = rnd.sum_down(x, axis=axis)
        hi = rnd.sum_up(x, axis=axis)
        for i in range(x.shape[0]):
            s = _exact_sum(x[i])
            assert Fraction(lo[i]) <= s <= Fraction(hi[i])
    # axis 0 (strided) and all axes
    lo0, hi0 = rnd.sum_down(x, axis=0), rnd.sum_up(x, axis=0)
    for j in range(min(x.shape[1], 20)):
        s = _exact_sum(x[:, j])
        assert Fraction(lo0[j]) <= s <= Fraction(hi0[j])
    s_all = _exact_sum(x.ravel())
    assert Fraction(float(rnd.sum_down(x))) <= s_all <= Fraction(float(rnd.sum_up(x)))


def test_sum_tightness_and_edge_cases() -> None:
    x = np.full(1000, 0.1)
    lo, hi = rnd.sum_down(x), rnd.sum_up(x)
    assert lo <= 100.0 * (1 + 1e-12) and hi >= 100.0 * (1 - 1e-12)
    assert (hi - lo) / 100.0 < 1e-12  # gamma_999 ~ 1.1e-13
    assert rnd.sum_down(np.array([1.0]), axis=0) == 1.0  # one term: exact
    assert rnd.sum_down(np.zeros((3, 0)), axis=1).shape == (3,)
    assert rnd.sum_up(np.array([np.inf, 1.0])) == np.inf
    assert rnd.sum_down(np.array([-np.inf, 1.0])) == -np.inf
    big = np.array([1.7e308, 1.7e308])
    assert rnd.sum_up(big) == np.inf and rnd.sum_down(big) <= 3.4e308


def test_gamma_factors() -> None:
    assert rnd.gamma(0) == 0.0
    for n in (1, 2, 10, 1000, 10**9):
        exact = Fraction(n) * Fraction(rnd.U) / (1 - Fraction(n) * Fraction(rnd.U))
        assert Fraction(rnd.gamma(n)) >= exact
        assert rnd.gamma(n) <= float(exact) * (1 + 1e-12)
        g = Fraction(rnd.gamma(n))
        assert Fraction(rnd.matmul_gamma(n)) >= g / (1 - g)
    assert rnd.gamma(2**60) == math.inf


def test_nonneg_product_error_bound_matches_float_matmul() -> None:
    """fl(X @ Y) for nonnegative X, Y lies within matmul_gamma of the exact product."""
    rng = np.random.default_rng(7)
    X = rng.random((50, 6, 6))
    Y = rng.random((50, 6, 6))
    P = X @ Y
    g = Fraction(rnd.matmul_gamma(6))
    for b in range(5):
        for i in range(6):
            for j in range(6):
                exact = sum(Fraction(X[b, i, k]) * Fraction(Y[b, k, j]) for k in range(6))
                assert exact <= (Fraction(P[b, i, j]) + 6 * Fraction(rnd.ETA)) * (1 + g)


# ---------------------------------------------------------------------------- scalar forms and compiled kernels
@functools.cache
def _compiled_scalar(f: object) -> object:
    """``f`` (a scalar form of this module) compiled like the interval kernels compile it."""
    import numba

    return numba.njit(fastmath=False, error_model="numpy")(f)


_NON_FINITE = np.array([np.inf, -np.inf, np.nan])


@pytest.mark.parametrize("compiled", [False, True])
@given(seed=st.integers(0, 2**32 - 1))
@settings(max_examples=5, deadline=None)
def test_scalar_forms_bit_identical_to_array_forms(compiled: bool, seed: int) -> None:
    """down1/up1/lib_down1/lib_up1/div_pi_*1 equal the array forms bit for bit (NaN and
    infinities included), in Python and as numba compiles them (no FMA, no reassociation)."""
    rng = np.random.default_rng(seed)
    x = np.concatenate([_random_floats(rng, 1500), SPECIAL, -SPECIAL, _NON_FINITE])
    wrap = _compiled_scalar if compiled else (lambda f: f)
    finite = x[np.isfinite(x) & (np.abs(x) <= 2.0**60)]  # div_pi_*: finite arguments
    with np.errstate(all="ignore"):
        cases = [
            (wrap(rnd.down1), x, (), rnd.down(x)),
            (wrap(rnd.up1), x, (), rnd.up(x)),
            (wrap(rnd.lib_down1), x, (rnd.LIB_ABS_TRIG,), rnd.lib_down(x)),
            (wrap(rnd.lib_up1), x, (rnd.LIB_ABS_TRIG,), rnd.lib_up(x)),
            (wrap(rnd.lib_down1), x, (rnd.LIB_ABS_EXP,), rnd.lib_down(x, rnd.LIB_ABS_EXP)),
            (wrap(rnd.lib_up1), x, (rnd.LIB_ABS_EXP,), rnd.lib_up(x, rnd.LIB_ABS_EXP)),
        ]
        for shift in (0.0, 0.5):
            cases.append((wrap(rnd.div_pi_down1), finite, (shift,), rnd.div_pi_down(finite, shift)))
            cases.append((wrap(rnd.div_pi_up1), finite, (shift,), rnd.div_pi_up(finite, shift)))
        for f, arg, extra, expected in cases:
            got = np.array([f(v, *extra) for v in arg.tolist()])  # type: ignore[operator]
            assert not np.isnan(got).any() and not np.isnan(expected).any()
            assert np.array_equal(got, expected), (f, extra)


@pytest.mark.parametrize("fname", ["sin", "cos"])
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-300, 1e-8, 1.0, 10.0, 1e3, 1e6]))
@settings(max_examples=25, deadline=None)
def test_library_margins_cover_compiled_sin_cos(fname: str, seed: int, scale: float) -> None:
    """The sin/cos that numba compiles (the C library via LLVM intrinsics, maybe another
    libm than numpy's), widened by lib_down/lib_up, contain the exact value (arb)."""
    from smap_core.arith import interval_kernels as ik

    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, 4000) * scale
    x = x[np.abs(x) <= rnd.SIN_COS_MAX_ARG]
    k = np.round(x / (np.pi / 2))
    x = np.concatenate([x, k * (np.pi / 2), np.nextafter(k * (np.pi / 2), np.inf),
                        np.nextafter(k * (np.pi / 2), -np.inf), [rnd.SIN_COS_MAX_ARG, -rnd.SIN_COS_MAX_ARG]])
    y = ik.library_values(fname, x)
    lo, hi = rnd.lib_down(y, rnd.LIB_ABS_TRIG), rnd.lib_up(y, rnd.LIB_ABS_TRIG)
    exact = [getattr(flint.arb(v), fname)() for v in x.tolist()]
    _check_bounds_arb(lo, hi, exact)


@given(seed=st.integers(0, 2**32 - 1))
@settings(max_examples=10, deadline=None)
def test_compiled_down_up_raw_bit_identical_to_numpy(seed: int) -> None:
    """``down_raw``/``up_raw`` take a compiled pass on contiguous arrays and five numpy
    passes otherwise: the same bits, every magnitude, infinities and NaN included."""
    assert rnd._DOWN_FLAT is not None and rnd._UP_FLAT is not None
    rng = np.random.default_rng(seed)
    x = np.concatenate([_random_floats(rng, 20000), SPECIAL, -SPECIAL, _NON_FINITE])
    strided = np.repeat(x, 2)[::2]  # not contiguous: the numpy path
    assert not strided.flags.c_contiguous
    with np.errstate(all="ignore"):
        for f in (rnd.down_raw, rnd.up_raw):
            got, ref = f(x), f(strided)
            assert np.array_equal(got.view(np.int64), ref.view(np.int64)), f.__name__
            assert not np.isnan(got).any()
        # shapes are kept, 0-d included
        assert rnd.up_raw(x[:12].reshape(3, 4)).shape == (3, 4)
        assert rnd.down_raw(np.array(1.0)).shape == ()


@pytest.mark.skipif(__import__("platform").machine() not in ("x86_64", "AMD64"), reason="x86-64 mnemonics")
def test_compiled_down_up_raw_contain_no_fma() -> None:
    import re

    a = np.zeros(8)
    for f in (rnd._DOWN_FLAT, rnd._UP_FLAT):
        f(a, np.empty(8))
        asm = "\n".join(f.inspect_asm().values())
        assert asm and not re.search(r"\bv?fn?m(add|sub)\w*", asm)


# --- sin/cos at the worst cases of argument reduction (the margin's own argument) ----------

# Doubles nearest to multiples k pi/2, |x| <= 2^20, with the smallest |x - k pi/2| (hence the
# tiniest sin or cos): found by the exhaustive search of test_worst_cases_are_the_worst (slow).
WORST_REDUCTION = [float.fromhex(h) for h in (
    "0x1.6c6cbc45dc8dep+5",   # k = 29: |cos x| = 6.19e-19 ~ 2^-60.49, the smallest
    "0x1.6c6cbc45dc8dep+6", "0x1.6c6cbc45dc8dep+7", "0x1.6c6cbc45dc8dep+8",
    "0x1.6c6cbc45dc8dep+9", "0x1.6c6cbc45dc8dep+10", "0x1.6c6cbc45dc8dep+11",
    "0x1.39c6fd67805a7p+18",  # k = 204551
    "0x1.39c6fd67805a7p+19",  # k = 409102
    "0x1.fffff538b89f7p+19",  # k = 667544, the largest multiple of pi/2 below 2^20
)]
SMALLEST_TRIG_LOG2 = -60.49


def _trig_edge_arguments() -> np.ndarray:
    x = np.array(WORST_REDUCTION + [rnd.SIN_COS_MAX_ARG, np.pi / 2, np.pi, 2 * np.pi])
    x = np.concatenate([x, np.nextafter(x, np.inf), np.nextafter(x, -np.inf)])
    return np.concatenate([x, -x])


def _ulp_errors(x: np.ndarray, y: np.ndarray, fname: str) -> list[float]:
    out = []
    for xi, yi in zip(x.tolist(), y.tolist()):
        exact = getattr(flint.arb(xi), fname)()
        out.append(float(abs(flint.arb(yi) - exact).mid()) / math.ulp(abs(float(exact.mid()))))
    return out


@pytest.mark.parametrize("fname", ["sin", "cos"])
@pytest.mark.parametrize("impl", ["numpy", "compiled"])
def test_sin_cos_at_the_worst_cases_of_argument_reduction(fname: str, impl: str) -> None:
    """At the doubles nearest to multiples of pi/2 (tiny results) and at +-2^20: the library
    reduces correctly (error <= 1 ulp of the *result*), the widened values contain the
    exact ones, and they do so with the relative widening alone."""
    from smap_core.arith import interval_kernels as ik

    x = _trig_edge_arguments()
    y = getattr(np, fname)(x) if impl == "numpy" else ik.library_values(fname, x)
    errs = _ulp_errors(x, y, fname)
    assert max(errs) <= 1.0, f"{impl} {fname}: {max(errs):.3g} ulp at {x[int(np.argmax(errs))]!r}"
    exact = [getattr(flint.arb(v), fname)() for v in x.tolist()]
    assert _check_bounds_arb(rnd.lib_down(y, rnd.LIB_ABS_TRIG), rnd.lib_up(y, rnd.LIB_ABS_TRIG), exact) == len(x)
    assert _check_bounds_arb(rnd.lib_down(y, 0.0), rnd.lib_up(y, 0.0), exact) == len(x)
    # the smallest result really is ~2^-60.49, and the absolute reserve is under a tenth of it
    tiny = min(abs(float(e.mid())) for e in exact)
    if fname == "cos":  # k = 29 is odd: the tiny value is a cosine
        assert abs(math.log2(tiny) - SMALLEST_TRIG_LOG2) < 0.01
    assert rnd.LIB_ABS_TRIG < tiny / 10


def test_lib_margins_at_their_edges() -> None:
    """The widening: >= 16 ulp at every binade edge (|y| = 1, 2^-k, just below a power of two),
    the absolute 2^-64 on top; zero widened to exactly [-2^-64, 2^-64]."""
    ys = np.array([1.0, np.nextafter(1.0, 0.0), 0.5, 2.0**-30, 2.0**-60, 6.19e-19, 1e-300, 5e-324])
    ys = np.concatenate([ys, -ys])
    lo, hi = rnd.lib_down(ys), rnd.lib_up(ys)
    for y, a, b in zip(ys.tolist(), lo.tolist(), hi.tolist()):
        need = 16 * math.ulp(y) + rnd.LIB_ABS_TRIG
        assert Fraction(y) - Fraction(a) >= Fraction(need) * Fraction(63, 64), (y, a)
        assert Fraction(b) - Fraction(y) >= Fraction(need) * Fraction(63, 64), (y, b)
    assert rnd.lib_down(0.0) == -rnd.LIB_ABS_TRIG and rnd.lib_up(0.0) == rnd.LIB_ABS_TRIG
    # the reserve's scope: with pi/2 to 64 bits a reduction near 2^20 would err by far more
    # than 2^-64; pi/2 needs about 84 bits (docstring of smap_core.arith.rounding)
    k_max = int(rnd.SIN_COS_MAX_ARG / (math.pi / 2))
    half_pi = flint.arb.pi() / 2
    for bits, too_big in ((64, True), (84, False)):  # pi/2 truncated to `bits` bits after the point
        truncated = flint.arb((half_pi * 2**bits).floor().unique_fmpz()) / 2**bits
        err = abs(truncated - half_pi) * k_max
        assert (err > flint.arb(2.0**-64)) is too_big, (bits, err)


@pytest.mark.slow
def test_worst_cases_are_the_worst() -> None:
    """Exhaustive: every multiple k pi/2 in (0, 2^20]; the nearest double and its two
    neighbours; the smallest distance is WORST_REDUCTION[0]'s, and numpy's sin/cos err by at
    most 1 ulp at all 2,002,632 arguments (about 30 s)."""
    half_pi = flint.arb.pi() / 2
    k_max = int(rnd.SIN_COS_MAX_ARG / (math.pi / 2))
    x = np.array([float(half_pi * k) for k in range(1, k_max + 1)])
    dist = [float(abs(flint.arb(v) - half_pi * k).mid()) for k, v in enumerate(x.tolist(), start=1)]
    order = np.argsort(dist)
    assert x[order[0]] == WORST_REDUCTION[0] and set(x[order[:7]]) == set(WORST_REDUCTION[:7])
    assert abs(math.log2(dist[order[0]]) - SMALLEST_TRIG_LOG2) < 0.01
    x = np.concatenate([x, np.nextafter(x, np.inf), np.nextafter(x, -np.inf)])
    for fname in ("sin", "cos"):
        assert max(_ulp_errors(x, getattr(np, fname)(x), fname)) <= 1.0
