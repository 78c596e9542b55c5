"""Compiled Taylor-model kernels (smap_core.arith.tm_kernels, smap_core.robot.tm_tape).

Containment against an independent reference, 50-digit mpmath: for points ``x`` of
``[-1, 1]^n`` (corners included) and the exact box point ``q = mid + rad x``,

* every operation of ``run_tape`` on random input models (any magnitudes, zero and
  infinite remainders): the exact result of the operation on the input functions at
  ``x`` (polynomial evaluated exactly plus a value of the remainder) lies in the
  result's polynomial at ``x`` plus its remainder;
* the robot's ``A`` from the replayed tape: ``A(q)`` (the recorded program evaluated in
  mpmath, itself checked against the float dynamics) lies in ``p(x) + I``;
* the pivots of ``precondition_eliminate``: the exact pivots of ``P A(q) Q`` (elimination
  in mpmath) lie in the kernel's pivot bounds.

Plus: the criterion's verdicts against the numpy Taylor-model path, and the kernel module
holds no rounding formula of its own (it composes ``rounding.up1``/``down1``).
"""

from __future__ import annotations

import ast
import itertools
import re

import mpmath
import numpy as np
import pytest

from smap_core.arith import rounding as rnd
from smap_core.arith import tm_kernels as tk
from smap_core.arith.taylor import TMSpace
from smap_core.engine import certificates as cert
from smap_core.engine.boxes import var_axes
from smap_core.robot import dynamics, interval_tape, tm_tape
from smap_core.robot.robot import load_robot

MP = mpmath.mp
MP.dps = 50


def _poly(space: TMSpace, coef: np.ndarray, x: list) -> mpmath.mpf:
    """The polynomial with float coefficients ``coef (P,)`` at ``x``, exactly (50 digits)."""
    total = mpmath.mpf(0)
    for t, e in enumerate(space.exponents):
        term = mpmath.mpf(float(coef[t]))
        for v, p in enumerate(e):
            if p:
                term *= x[v] ** int(p)
        total += term
    return total


def _points(n: int, rng: np.random.Generator, k: int) -> list[list]:
    corners = [list(c) for c in itertools.product((-1.0, 1.0), repeat=n)][:8]
    rand = [list(rng.uniform(-1, 1, size=n)) for _ in range(k)]
    return [[mpmath.mpf(v) for v in p] for p in corners + rand + [[0.0] * n]]


def _inside(v: mpmath.mpf, lo: float, hi: float) -> bool:
    return mpmath.mpf(lo) <= v <= mpmath.mpf(hi)


# ----------------------------------------------------------------- single operations
OPS = {
    "mul": (tk.MUL, 0, 1, 0.0, lambda a, b, c: a * b),
    "sqr": (tk.SQR, 0, -1, 0.0, lambda a, b, c: a * a),
    "add": (tk.ADD, 0, 1, 0.0, lambda a, b, c: a + b),
    "sub": (tk.SUB, 0, 1, 0.0, lambda a, b, c: a - b),
    "neg": (tk.NEG, 0, -1, 0.0, lambda a, b, c: -a),
    "addc": (tk.ADDC, 0, -1, 0.1, lambda a, b, c: a + c),
    "csub": (tk.CSUB, 0, -1, -3.7, lambda a, b, c: c - a),
    "mulc": (tk.MULC, 0, -1, -1.3e-7, lambda a, b, c: a * c),
    "mulc_pos": (tk.MULC, 0, -1, 7.25e5, lambda a, b, c: a * c),
    "const": (tk.CONST, -1, -1, 2.0 / 3.0, lambda a, b, c: c),
}


def _random_models(rng: np.random.Generator, B: int, space: TMSpace, regime: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    P = space.size
    scale = {"unit": 1.0, "huge": 1e150, "tiny": 1e-150, "mixed": 10.0 ** rng.uniform(-20, 20, size=(B, 2, 1))}[regime]
    coef = rng.normal(size=(B, 2, P)) * scale
    coef[rng.random(size=coef.shape) < 0.2] = 0.0
    rad = np.abs(rng.normal(size=(B, 2))) * 1e-6 * np.max(np.abs(coef), axis=-1)
    rad[rng.random(size=rad.shape) < 0.2] = 0.0
    off = rng.normal(size=(B, 2)) * rad
    return coef, off - rad, off + rad


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("regime", ["unit", "huge", "tiny", "mixed"])
@pytest.mark.parametrize("name", list(OPS))
def test_tape_operations_enclose(name: str, regime: str, order: int) -> None:
    op, a, b, c, exact = OPS[name]
    space = TMSpace(3, order)
    rng = np.random.default_rng(abs(hash((name, regime, order))) % 2**32)
    B = 24
    coef, lo, hi = _random_models(rng, B, space, regime)
    prog = (np.array([op]), np.array([a]), np.array([b]), np.array([c]), np.array([2]))
    out_c, out_lo, out_hi = np.empty((B, 1, space.size)), np.empty((B, 1)), np.empty((B, 1))
    tk.run_tape(*prog, 3, coef, lo, hi, np.array([2]), out_c, out_lo, out_hi, space.nvars, order, *tk.tables(space),
                tm_tape.kernel_constants(space, 1), *_EVERY_PAIR)
    checked = 0
    for box in range(B):
        for x in _points(3, rng, 3):
            for wa, wb in ((0.0, 1.0), (1.0, 0.0), (0.5, 0.5)):
                fa = _poly(space, coef[box, 0], x) + mpmath.mpf(lo[box, 0]) * wa + mpmath.mpf(hi[box, 0]) * (1 - wa)
                fb = _poly(space, coef[box, 1], x) + mpmath.mpf(lo[box, 1]) * wb + mpmath.mpf(hi[box, 1]) * (1 - wb)
                v = exact(fa, fb, mpmath.mpf(c)) - _poly(space, out_c[box, 0], x)
                assert _inside(v, out_lo[box, 0], out_hi[box, 0]), (name, regime, box, x)
                checked += 1
    assert checked == B * 12 * 3


def test_infinite_remainder_propagates() -> None:
    space = TMSpace(2, 2)
    coef = np.ones((1, 2, space.size))
    lo, hi = np.array([[-np.inf, 0.0]]), np.array([[np.inf, 0.0]])
    for op in (tk.MUL, tk.ADD, tk.MULC, tk.SUB):
        out_c, out_lo, out_hi = np.empty((1, 1, space.size)), np.empty((1, 1)), np.empty((1, 1))
        tk.run_tape(np.array([op]), np.array([0]), np.array([1]), np.array([0.0 if op == tk.MULC else 1.0]), np.array([2]), 3,
                    coef, lo, hi, np.array([2]), out_c, out_lo, out_hi, 2, 2, *tk.tables(space), tm_tape.kernel_constants(space, 1), *_EVERY_PAIR)
        assert out_lo[0, 0] == -np.inf and out_hi[0, 0] == np.inf, op  # 0 * inf included: never NaN, never finite


# ----------------------------------------------------------------- the robot's A
def _mp_program(prog: interval_tape.Program, q: list) -> list:
    """The recorded program (the generic dynamics' operations) evaluated in mpmath at ``q``."""
    n = prog.n
    slots = [mpmath.cos(v) for v in q] + [mpmath.sin(v) for v in q]
    for o, a, b, c in zip(prog.op, prog.a, prog.b, prog.c):
        c = mpmath.mpf(float(c))
        if o == tm_tape.CONST:
            slots.append(c)
        elif o == tm_tape.ADD:
            slots.append(slots[a] + slots[b])
        elif o == tm_tape.SUB:
            slots.append(slots[a] - slots[b])
        elif o == tm_tape.MUL:
            slots.append(slots[a] * slots[b])
        elif o == tm_tape.SQR:
            slots.append(slots[a] * slots[a])
        elif o == tm_tape.NEG:
            slots.append(-slots[a])
        elif o == tm_tape.ADDC:
            slots.append(slots[a] + c)
        elif o == tm_tape.MULC:
            slots.append(slots[a] * c)
        elif o == tm_tape.CSUB:
            slots.append(c - slots[a])
        elif o == interval_tape.RECIP:
            slots.append(1 / slots[a])
    assert len(slots) == 2 * n + len(prog.op)
    return [slots[s] for s in prog.out]


def _boxes(robot, rng: np.random.Generator, B: int, width: float) -> tuple[np.ndarray, np.ndarray]:
    n = robot.n
    c = rng.uniform(-1.4, 1.4, size=(B, n))
    r = width * rng.uniform(0.3, 1.0, size=(B, n))
    lo, hi = c - r, c + r
    lo[:, -1] = hi[:, -1] = c[:, -1]  # the unsearched last joint, held
    return lo, hi


def _exact_q(lo: np.ndarray, hi: np.ndarray, axes: list[int], x: list) -> list:
    q = [mpmath.mpf(float(v)) for v in lo]
    for v, j in enumerate(axes):
        q[j] = (mpmath.mpf(float(lo[j])) + mpmath.mpf(float(hi[j]))) / 2 + (mpmath.mpf(float(hi[j])) - mpmath.mpf(float(lo[j]))) / 2 * x[v]
    return q


@pytest.mark.parametrize("robot_name", ["planar3", "spatial6"])
@pytest.mark.parametrize("order", [1, 2, 3])
def test_a_matrix_tape_encloses_mpmath(robot_name: str, order: int) -> None:
    robot = load_robot(robot_name)
    model = robot.model
    rng = np.random.default_rng(11 + order)
    lo, hi = _boxes(robot, rng, 3, 0.05)
    axes = var_axes(lo, hi)
    space = TMSpace(len(axes), order)
    coef, rlo, rhi = tm_tape.a_matrix(model, space, lo, hi, axes)
    prog = interval_tape.record(lambda q: {"A": dynamics.a_matrix(model, q)}, model.n)
    d = coef.shape[1]
    for box in range(len(lo)):
        for x in _points(len(axes), rng, 1)[-3:]:
            q = _exact_q(lo[box], hi[box], axes, x)
            exact = _mp_program(prog, q)
            qf = np.array([float(v) for v in q])
            ref = dynamics.a_matrix(model, qf[None])[0]  # the program is the float dynamics
            assert np.allclose(np.array([float(v) for v in exact]).reshape(d, d), ref, rtol=1e-9, atol=1e-9)
            for e in range(d * d):
                i, j = divmod(e, d)
                v = exact[e] - _poly(space, coef[box, i, j], x)
                assert _inside(v, rlo[box, i, j], rhi[box, i, j]), (robot_name, box, i, j)
    assert np.all(np.isfinite(rhi - rlo)) and np.median(rhi - rlo) < 1e-2  # and the remainders are small on small boxes


@pytest.mark.parametrize("robot_name,order,root", [("planar3", 2, 0), ("spatial6", 2, 0), ("spatial7", 2, 0), ("spatial6", 3, 0),
                                                   ("spatial7", 3, 0), ("spatial6", 3, 2), ("spatial6", 2, 2), ("spatial7", 2, 2),
                                                   ("spatial6", 2, 5)])
def test_generalized_jacobian_tape_encloses_mpmath(robot_name: str, order: int, root: int) -> None:
    """J* (eq. 8, with the Taylor-model reciprocal of inverse3's determinant) from the tape,
    in the spacecraft's frame and in the frame of another body (``root``: the program's
    float values are the float J* rotated into that body's frame)."""
    robot = load_robot(robot_name)
    model = robot.model
    rng = np.random.default_rng(7)
    lo, hi = _boxes(robot, rng, 3, 0.03)
    axes = var_axes(lo, hi)
    space = TMSpace(len(axes), order)
    coef, rlo, rhi = tm_tape.generalized_jacobian(model, space, lo, hi, axes, root=root)
    prog = interval_tape.record(lambda q: {"J": dynamics.generalized_jacobian(model, q, root=root)}, model.n)
    assert interval_tape.RECIP in prog.op
    m_, n_ = coef.shape[1], coef.shape[2]
    for box in range(len(lo)):
        for x in _points(len(axes), rng, 1)[-3:]:
            q = _exact_q(lo[box], hi[box], axes, x)
            exact = _mp_program(prog, q)
            qf = np.array([float(v) for v in q])
            J = robot.generalized_jacobian(qf[None])[0]
            if root:  # the twists of S seen from body root: both halves rotated by its R^T
                Rt = dynamics.chain_kinematics(model, qf[None]).R[root][0].T
                J = np.vstack([Rt @ J[:3], Rt @ J[3:]])
            assert np.allclose(np.array([float(v) for v in exact]).reshape(m_, n_), J, rtol=1e-8, atol=1e-9)
            for e in range(m_ * n_):
                i, j = divmod(e, n_)
                assert _inside(exact[e] - _poly(space, coef[box, i, j], x), rlo[box, i, j], rhi[box, i, j]), (robot_name, box, i, j)
    assert np.all(np.isfinite(rhi - rlo))


def test_reciprocal_where_zero_may_be_in_the_divisor() -> None:
    """RECIP of a model whose range contains 0: the whole line, never a finite bound."""
    space = TMSpace(2, 2)
    coef = np.zeros((2, 1, space.size))
    coef[0, 0, 0], coef[0, 0, 1] = 0.5, 1.0  # 0.5 + x_0: crosses 0
    coef[1, 0, 0], coef[1, 0, 1] = 2.0, 0.5  # 2 + x_0 / 2: does not
    lo, hi = np.zeros((2, 1)), np.zeros((2, 1))
    out_c, out_lo, out_hi = np.empty((2, 1, space.size)), np.empty((2, 1)), np.empty((2, 1))
    tk.run_tape(np.array([tk.RECIP]), np.array([0]), np.array([-1]), np.array([0.0]), np.array([1]), 2, coef, lo, hi,
                np.array([1]), out_c, out_lo, out_hi, 2, 2, *tk.tables(space), tm_tape.kernel_constants(space, 1), *_EVERY_PAIR)
    assert out_lo[0, 0] == -np.inf and out_hi[0, 0] == np.inf
    assert np.isfinite(out_lo[1, 0]) and np.isfinite(out_hi[1, 0])
    for xv in np.linspace(-1, 1, 9):
        x = [mpmath.mpf(float(xv)), mpmath.mpf(0.3)]
        v = 1 / (2 + x[0] / 2) - _poly(space, out_c[1, 0], x)
        assert _inside(v, out_lo[1, 0], out_hi[1, 0])


def test_interval_tape_reciprocal() -> None:
    """The interval replay of a recorded reciprocal: J* on point boxes encloses the float J*."""
    from smap_core.arith.interval import Interval

    robot = load_robot("spatial6")
    prog = interval_tape.record(lambda q: {"J": dynamics.generalized_jacobian(robot.model, q)}, robot.n)
    q = np.random.default_rng(2).uniform(-1.2, 1.2, size=(50, robot.n))
    J = prog.evaluate(Interval.point(q))["J"]
    ref = robot.generalized_jacobian(q)
    tol = 1e-9 * (1 + np.abs(ref))
    assert np.all(J.lo <= ref + tol) and np.all(ref - tol <= J.hi) and np.all(J.hi - J.lo < 1e-8)


def test_a_matrix_tape_close_to_numpy_path() -> None:
    """The replayed tape and the numpy Taylor-model path compute the same polynomial
    (to rounding) with remainders of the same size."""
    from smap_core.arith.taylor import variables

    robot = load_robot("spatial6")
    rng = np.random.default_rng(5)
    lo, hi = _boxes(robot, rng, 64, 0.04)
    axes = var_axes(lo, hi)
    space = TMSpace(len(axes), 2)
    coef, rlo, rhi = tm_tape.a_matrix(robot.model, space, lo, hi, axes)
    T = dynamics.a_matrix(robot.model, variables(space, lo, hi, var_axes=axes))
    ref = np.moveaxis(T.coeffs, 0, -1)
    assert np.allclose(coef, ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())
    width, ref_width = rhi - rlo, T.rem.hi - T.rem.lo
    assert np.all(width <= 2.0 * ref_width + 1e-12)


# ----------------------------------------------------------------- elimination
def _mp_pivots(X: mpmath.matrix) -> list:
    d = X.rows
    X = X.copy()
    piv = []
    for k in range(d):
        piv.append(X[k, k])
        for i in range(k + 1, d):
            f = X[i, k] / X[k, k]
            for j in range(k + 1, d):
                X[i, j] -= f * X[k, j]
    return piv


@pytest.mark.parametrize("robot_name,matrix,order,root", [("planar3", "A", 2, 0), ("planar3", "J", 2, 0), ("spatial6", "A", 2, 0),
                                                           ("spatial6", "J", 2, 0), ("spatial7", "J", 2, 0), ("spatial7", "J", 1, 0),
                                                           ("spatial6", "A", 3, 0), ("spatial6", "J", 3, 0), ("spatial7", "J", 3, 0),
                                                           ("spatial6", "J", 2, 2), ("spatial6", "J", 3, 2), ("spatial7", "J", 2, 2)])
def test_pivot_bounds_enclose_mpmath(robot_name: str, matrix: str, order: int, root: int) -> None:
    """Square ``A``/``J*`` and the redundant arm's wide ``J*`` (6x7, ``Q`` of shape (7, 6)), orders 1 to 3;
    ``J*`` also in the frame of body 2 (``pj2r``, ``pcs3r``'s ``pj3``, ``pr2r``)."""
    robot = load_robot(robot_name)
    model = robot.model
    rng = np.random.default_rng(21)
    lo, hi = _boxes(robot, rng, 4, 0.02)
    axes = var_axes(lo, hi)
    space = TMSpace(len(axes), order)
    plo, phi, good = cert.pivot_bounds_compiled(model, lo, hi, order=order, matrix=matrix, root=root)
    finite, d = _pivots_inside(model, matrix, space, lo, hi, axes, plo, phi, good, lambda: _points(len(axes), rng, 1)[-3:], root=root)
    assert finite > 0.9 * len(lo) * 3 * d  # the bounds were finite: the test checked them


def _pivots_inside(model, matrix: str, space: TMSpace, lo, hi, axes, plo, phi, good, points, *, root: int = 0) -> tuple[int, int]:
    """Assert the exact pivots of ``P A(q) Q`` (elimination in mpmath, ``P``, ``Q`` the
    kernel's SVD factors) lie in ``[plo, phi]`` at the points ``points()`` of each box
    (``root``: ``J*`` in the frame of that body); returns ``(bounds checked that were finite, d)``."""
    if matrix == "A":
        fn, gen = tm_tape.a_matrix, dynamics.a_matrix
    else:
        fn = lambda *args: tm_tape.generalized_jacobian(*args, root=root)  # noqa: E731
        gen = lambda m, q: dynamics.generalized_jacobian(m, q, root=root)  # noqa: E731
    coef, _, _ = fn(model, space, lo, hi, axes)
    Pm, Qm, _ = cert._svd_factors(coef[..., 0])
    prog = interval_tape.record(lambda q: {"A": gen(model, q)}, model.n)
    d, cols = coef.shape[1], coef.shape[2]
    assert Pm.shape[1:] == (d, d) and Qm.shape[1:] == (cols, d)
    finite = 0
    for box in range(len(lo)):
        assert good[box]
        for x in points():
            A = mpmath.matrix(d, cols)
            for e, v in enumerate(_mp_program(prog, _exact_q(lo[box], hi[box], axes, x))):
                A[e // cols, e % cols] = v
            X = mpmath.matrix(Pm[box].tolist()) * A * mpmath.matrix(Qm[box].tolist())
            for k, p in enumerate(_mp_pivots(X)):
                assert _inside(p, plo[box, k], phi[box, k]), (matrix, box, k)
                finite += np.isfinite(phi[box, k])
    return finite, d


# ----------------------------------------------------------------- against the numpy path
@pytest.mark.parametrize("scenario,splits", [("planar3", 4), ("spatial6-small", 6)])
def test_verdicts_match_numpy_path(scenario: str, splits: int, monkeypatch: pytest.MonkeyPatch) -> None:
    from smap_core.engine import search
    from smap_core.engine.compute import build_problem

    problem, _ = build_problem(scenario)
    lo, hi = search.initial_boxes(problem)
    for _ in range(splits):
        lo, hi = search.bisect(lo, hi, problem.searched)
    model = load_robot(problem.robot).model
    for crit, order in itertools.product((cert.pa, cert.pj), (1, 2)):
        fast = crit(model, lo, hi, order=order)
        monkeypatch.setattr(cert, "COMPILED", False)
        ref = crit(model, lo, hi, order=order)
        monkeypatch.setattr(cert, "COMPILED", True)
        if order == 2:
            assert ref.sum() > 0 and (~ref).sum() > 0  # both verdicts occur
        assert np.count_nonzero(fast != ref) <= 0.002 * len(lo), (order, np.count_nonzero(fast & ~ref), np.count_nonzero(ref & ~fast))


def test_rank_verdicts_match_numpy_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """``pr`` on the redundant arm's wide J*: the compiled kernel (Q of shape (7, 6)) and the numpy path."""
    from smap_core.engine import search
    from smap_core.engine.compute import build_problem

    problem, _ = build_problem("spatial7-small")
    lo, hi = search.initial_boxes(problem)
    for _ in range(4):
        lo, hi = search.bisect(lo, hi, problem.searched)
    model = load_robot(problem.robot).model
    for order in (1, 2):
        fast = cert.pr(model, lo, hi, order=order)
        monkeypatch.setattr(cert, "COMPILED", False)
        ref = cert.pr(model, lo, hi, order=order)
        monkeypatch.setattr(cert, "COMPILED", True)
        if order == 2:
            assert ref.sum() > 0 and (~ref).sum() > 0  # both verdicts occur
        assert np.count_nonzero(fast != ref) <= 0.01 * len(lo), (order, np.count_nonzero(fast & ~ref), np.count_nonzero(ref & ~fast))


# ----------------------------------------------------------------- rounding discipline
def test_kernels_round_only_through_rounding() -> None:
    """The kernels (and their scalar operations, ``tm_ops``) compose rounding's scalar forms;
    they hold no rounding formula or constant."""
    from smap_core.arith import tm_ops

    for path in (tk.__file__, tm_ops.__file__):
        tree = ast.parse(open(path).read())
        names = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
        names |= {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
        assert not names & {"nextafter", "EPS", "ETA", "LIB_REL", "down_raw", "up_raw", "gamma", "spacing"}, (path, names)
        assert {"_down", "_up"} <= names, path
        consts = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, float)}
        assert not consts & {rnd.EPS, rnd.ETA, rnd.U, rnd.LIB_REL, rnd.LIB_ABS_TRIG}, (path, consts)
    assert {"down1", "up1"} <= {n.attr for n in ast.walk(ast.parse(open(tm_ops.__file__).read())) if isinstance(n, ast.Attribute)}


@pytest.mark.skipif(__import__("platform").machine() not in ("x86_64", "AMD64"), reason="x86-64 mnemonics")
def test_kernels_contain_no_fma() -> None:
    """No fused multiply-add: every bound is computed as the separately rounded operations
    the error analysis assumes."""
    import numba

    robot = load_robot("planar3")
    lo, hi = _boxes(robot, np.random.default_rng(0), 2, 0.01)
    cert.pivot_bounds_compiled(robot.model, lo, hi, order=2)  # every kernel has run: signatures known
    cert.pivot_bounds_compiled(robot.model, lo, hi, order=2, ball=True)
    from smap_core.arith.taylor_space import ball_weights

    space = TMSpace(2, 2)
    qi, qj, _ = tk.tables(space)
    C, R = np.ones((1, space.size, 1)), np.zeros((1, 1))
    sq = np.ascontiguousarray(space.power_index[:, 2])
    for f in (tk._bound1, tk._range, tk._bound_ball):  # called from Python too: a signature even where the callers came from the cache
        f(C, R, R, 0, 0, 2, 2, qi, qj, sq, *(() if f is tk._bound1 else (ball_weights(space),)))
    tk._range_block(C, R, R, 0, 1, 2, 2, qi, qj, sq, ball_weights(space), np.empty(1), np.empty(1), np.empty((3, 1)))
    for f in (tk.run_tape, tk.precondition_eliminate, tk._mul, tk._add, tk._mulc, tk._summary, tk._bound1, tk._bound_ball, tk._range, tk._range_block, tk._reciprocal,
              tk._float_matmul_entry, tk._addc, tk._mul_interval_lane):
        assert f.signatures, f
        g = numba.njit(fastmath=False, nogil=True, error_model="numpy")(f.py_func)  # as tk._op, uncached
        for sig in f.signatures:
            g.compile(sig)
            asm = g.inspect_asm(sig)
            assert asm and not re.search(r"\bv?fn?m(add|sub)\w*", asm), f


# ----------------------------------------------------------------- the maps
@pytest.mark.parametrize("criterion", ["pa2", "pj2"])
@pytest.mark.parametrize("scenario,kw", [("spatial6-small", {}), ("planar3", dict(epsilon=0.04, initial_splits=6))])
def test_compiled_map_no_larger(scenario: str, kw: dict, criterion: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The map with the compiled kernels has at most the volume of the numpy path's map."""
    from smap_core.engine.compute import compute_map

    def volume(smap) -> float:
        return float(np.prod(np.where(smap.searched, smap.upper - smap.lower, 1.0), axis=1).sum())

    fast = compute_map(scenario, criterion=criterion, workers=1, **kw)
    monkeypatch.setattr(cert, "COMPILED", False)
    ref = compute_map(scenario, criterion=criterion, workers=1, **kw)
    assert len(ref) > 100
    assert volume(fast) <= volume(ref) * (1 + 1e-12)
    assert fast.stats["boxes_evaluated"] <= 1.01 * ref.stats["boxes_evaluated"]


@pytest.mark.parametrize("n, nvars, order", [(6, 5, 2), (3, 3, 2), (6, 5, 3)])
def test_input_models_made_once_per_distinct_pair_are_the_same_bits(n: int, nvars: int, order: int, monkeypatch) -> None:
    """``tm_tape.input_models`` makes the models of each distinct ``(lo, hi)`` of a coordinate
    once and keeps them: the arrays equal, bit for bit, ``sincos(variables(...))`` on the
    whole batch (dyadic boxes as the search makes them, signed zeros, a held coordinate),
    with an empty cache, a partly filled one, a full one, and one emptied on the way."""
    from smap_core.arith.taylor import variables
    from smap_core.arith.taylor_ops import sincos

    rng = np.random.default_rng(5)
    grid = np.linspace(-2.0, 2.0, 17)
    i = rng.integers(0, 16, (1500, n))
    lo, hi = grid[i], grid[i + 1]
    if nvars < n:
        lo[:, -1] = hi[:, -1] = 0.3
    zero = lo == 0.0
    zero[::2] = False
    lo[zero] = -0.0
    space, axes = TMSpace(nvars, order), list(range(nvars))

    def check(lo, hi):
        got = tm_tape.input_models(space, lo, hi, axes)
        S, C = sincos(variables(space, lo, hi, var_axes=axes))
        want = (np.moveaxis(np.concatenate([C.coeffs, S.coeffs], axis=-1), 0, -1),
                np.concatenate([C.rem.lo, S.rem.lo], axis=-1), np.concatenate([C.rem.hi, S.rem.hi], axis=-1))
        for g, w in zip(got, want):
            assert g.shape == w.shape and g.flags.c_contiguous
            np.testing.assert_array_equal(g.view(np.int64), np.ascontiguousarray(w).view(np.int64))

    tm_tape._MODEL_CACHE.clear()
    check(lo[:40], hi[:40])  # nothing kept yet
    kept = len(tm_tape._MODEL_CACHE)
    assert kept > 0
    check(lo, hi)  # some pairs kept, most new
    assert len(tm_tape._MODEL_CACHE) > kept
    check(lo[::-1], hi[::-1])  # every pair kept
    monkeypatch.setattr(tm_tape, "_MODEL_CACHE_MAX", 20)
    check(lo[:300] + 4.0, hi[:300] + 4.0)  # more new pairs than the cache holds: emptied first
    assert len(tm_tape._MODEL_CACHE) <= 20 + 16 * n
    empty = tm_tape.input_models(space, lo[:0], hi[:0], axes)
    assert [e.shape for e in empty] == [(0, 2 * n, space.size), (0, 2 * n), (0, 2 * n)]


def test_distinct_rows_against_numpy_unique() -> None:
    from smap_core.arith.algebra import distinct_rows

    a = np.random.default_rng(2).integers(-2, 3, (3000, 4)).astype(float)
    a[::7, 0] = -0.0
    first, inverse = distinct_rows(a)
    np.testing.assert_array_equal(a[first][inverse].view(np.int64), a.view(np.int64))
    bits = np.unique(a.view(np.int64), axis=0)
    assert len(first) == len(bits)


@pytest.mark.parametrize("order,root", [(2, 0), (3, 0), (3, 2)])
def test_tape_results_do_not_depend_on_the_block(order: int, root: int) -> None:
    """``run_tape`` and the elimination compute each box alone: a batch that fills several
    blocks and a last partial one gives, box for box and bit for bit, what each box gives on
    its own. At order 3 a full block sums each coefficient's product pairs four at a time and
    a single box pair by pair (``tm_kernels.GROUP_MIN``): the same bits."""
    from smap_core.engine import certificates as cert

    model = load_robot("spatial6").model
    rng = np.random.default_rng(8)
    B = 2 * tk.TAPE_BLOCK + 7
    c = rng.uniform(-1.5, 1.5, (B, 6))
    w = np.r_[rng.uniform(0.01, 0.2, 5), 0.0]
    lo, hi = c - w, c + w
    space, axes = TMSpace(5, order), [0, 1, 2, 3, 4]
    with np.errstate(all="ignore"):
        batch = tm_tape.generalized_jacobian(model, space, lo, hi, axes, root=root)
        pivots = cert.pivot_bounds_compiled(model, lo, hi, order=order, matrix="J", root=root)
        assert np.any(np.isfinite(pivots[0][:, -1]))  # some boxes reach the last pivot
        for b in (0, tk.TAPE_BLOCK - 1, tk.TAPE_BLOCK, B - 1):
            alone = tm_tape.generalized_jacobian(model, space, lo[b : b + 1], hi[b : b + 1], axes, root=root)
            for x, y in zip(batch, alone):
                np.testing.assert_array_equal(x[b : b + 1].view(np.int64), y.view(np.int64))
            one = cert.pivot_bounds_compiled(model, lo[b : b + 1], hi[b : b + 1], order=order, matrix="J", root=root)
            for x, y in zip(pivots, one):
                np.testing.assert_array_equal(x[b : b + 1].view(np.uint8), y.view(np.uint8))


_UNLISTED = (np.zeros((3, 0), np.int64), np.zeros(0, np.int64))
"""``run_tape``'s ``plist, pstart`` when the products scan the whole pair table."""
_EVERY_PAIR = (np.zeros(0, np.int64), np.zeros(0, np.int64), *_UNLISTED)
"""``run_tape``'s ``mono, in_vars, plist, pstart`` when no variables are followed: every product pair."""


@pytest.mark.parametrize("robot_name", ["planar3", "spatial6", "spatial7"])
@pytest.mark.parametrize("order", [1, 2, 3])
def test_products_skip_exact_zeros_bit_for_bit(robot_name: str, order: int) -> None:
    """Following each slot's variables (``tm_tape.input_vars``) skips only products of exact
    zeros: the robots' recorded ``A`` and ``J*`` (spacecraft's frame and body 2's), on every
    joint and on two, give the same bits as every pair (``_EVERY_PAIR``), blocks and the
    reuse of slots included; and so do, at order 3, each product's own pair lists
    (``TMProgram.product_pairs``), which run no other pair."""
    model = load_robot(robot_name).model
    rng = np.random.default_rng(11 + order)
    progs = [tm_tape.a_matrix_program(model), tm_tape.generalized_jacobian_program(model, 0),
             tm_tape.generalized_jacobian_program(model, min(2, model.n))]
    B = tk.TAPE_BLOCK + 5
    skipped = 0
    for axes in (list(range(model.n - 1)), sorted({1, model.n - 2})):
        space = TMSpace(len(axes), order)
        c = rng.uniform(-1.5, 1.5, (B, model.n))
        w = np.zeros_like(c)
        w[:, axes] = rng.uniform(0.01, 0.4, (B, len(axes)))
        coef, lo, hi = tm_tape.input_models(space, c - w, c + w, axes)
        vars_ = tm_tape.input_vars(space, coef)
        assert np.all(np.isin(vars_, [0] + [1 << j for j in range(len(axes))])), vars_  # one variable, or none
        skipped += int(np.sum(vars_ == 0))
        for prog in progs:
            runs = []
            tails = [(tm_tape.monomial_vars(space), vars_, *_UNLISTED), _EVERY_PAIR]
            if order >= 3:
                plist, pstart = prog.product_pairs(space, vars_)
                tails.append((tm_tape.monomial_vars(space), vars_, plist, pstart))
                every = int(np.sum(np.isin(prog.op, [tm_tape.MUL, tm_tape.SQR]))) * int(np.sum(tk.tables(space)[2][2] > space.nvars))
                assert pstart[-1] < every  # fewer pairs than the table's
            for tail in tails:
                oc, ol, oh = np.empty((B, len(prog.out), space.size)), np.empty((B, len(prog.out))), np.empty((B, len(prog.out)))
                with np.errstate(all="ignore"):
                    tk.run_tape(prog.op, prog.a, prog.b, prog.c, prog.dst, prog.n_slots, coef, lo, hi, prog.out, oc, ol, oh,
                                space.nvars, order, *tk.tables(space), tm_tape.kernel_constants(space, 1), *tail)
                runs.append((oc, ol, oh))
            for other in runs[1:]:
                for x, y in zip(runs[0], other):
                    np.testing.assert_array_equal(x.view(np.int64), y.view(np.int64))
    assert skipped > 0  # the held joints' models are constants


def test_input_vars_counts_every_nonzero_coefficient() -> None:
    """A coefficient that is not exactly zero in one box (a NaN included) puts its
    monomial's variables in the input's bits; signed zeros do not."""
    space = TMSpace(3, 3)
    mono = tm_tape.monomial_vars(space)
    assert mono[0] == 0 and list(mono[1:4]) == [1, 2, 4]
    coef = np.zeros((4, 3, space.size))
    coef[2, 0, space.index((0, 1, 1))] = 1e-300
    coef[1, 1, space.index((0, 0, 2))] = np.nan
    coef[3, 2, space.index((1, 0, 0))] = -0.0
    coef[:, :, 0] = 1.0
    assert list(tm_tape.input_vars(space, coef)) == [6, 4, 0]


# ----------------------------------------------------------------- bounds over the unit ball
def _ball_points(n: int, rng: np.random.Generator, k: int) -> list[list]:
    """Points of the unit ball ``|x|_2 <= 1`` in 50 digits: random directions normalized in
    mpmath (on the sphere to 50 digits), random points inside, the maximizers of each kind
    of cubic monomial (``x_0^2 x_1``: ``(sqrt(2/3), sqrt(1/3))``; ``x_0 x_1 x_2``: ``1/sqrt 3``
    each), the unit vectors with both signs and the centre."""
    pts = []
    for _ in range(k):
        u = [mpmath.mpf(float(v)) for v in rng.normal(size=n)]
        norm = mpmath.sqrt(sum(v * v for v in u))
        scale = 1 if len(pts) % 2 == 0 else mpmath.mpf(float(rng.uniform(0, 1)))
        pts.append([v / norm * scale for v in u])
    for s in (1, -1):
        pts.append([s * mpmath.sqrt(mpmath.mpf(2) / 3), s * mpmath.sqrt(mpmath.mpf(1) / 3)] + [mpmath.mpf(0)] * (n - 2))
        pts.append([s / mpmath.sqrt(3)] * 3 + [mpmath.mpf(0)] * (n - 3))
        pts += [[mpmath.mpf(s if v == j else 0) for v in range(n)] for j in range(n)]
    return pts + [[mpmath.mpf(0)] * n]


@pytest.mark.parametrize("order", [1, 2, 3])
def test_range_block_is_range_bit_for_bit(order: int) -> None:
    """``_range_block`` (the elimination's and the reciprocal's bounds, the boxes side by
    side) gives each box ``_range``'s bounds bit for bit, over the box and over the ball,
    special values included."""
    from smap_core.arith.taylor_space import ball_weights

    n = 5
    space = TMSpace(n, order)
    rng = np.random.default_rng(70 + order)
    K = 37
    C = rng.normal(size=(2, space.size, K)) * rng.choice([1e-3, 1.0, 1e3], size=(2, space.size, K))
    C[rng.random(size=C.shape) < 0.3] = 0.0
    C[0, 1, 3] = np.inf
    C[0, 2, 5] = np.nan
    C[0, :, 7] = -0.0
    RL = -np.abs(rng.normal(size=(2, K))) * 1e-6
    RH = np.abs(rng.normal(size=(2, K))) * 1e-6
    RH[0, 9] = np.inf
    qi, qj, _ = tk.tables(space)
    sq = np.ascontiguousarray(space.power_index[:, min(order, 2)])
    for bw in (np.empty(0), ball_weights(space)):
        for t in (0, 1):
            lo, hi, W = np.full(K, 7.0), np.full(K, 7.0), np.empty((3, K))
            m = K - 2  # the last two boxes are not bounded
            tk._range_block(C, RL, RH, t, m, n, order, qi, qj, sq, bw, lo, hi, W)
            for r in range(m):
                want = tk._range(C, RL, RH, t, r, n, order, qi, qj, sq, bw)
                got = (lo[r], hi[r])
                assert np.array_equal(np.array(got).view(np.int64), np.array(want).view(np.int64), equal_nan=False) or (
                    np.isnan(got).tolist() == np.isnan(want).tolist() and np.array_equal(np.nan_to_num(got), np.nan_to_num(want))), (t, r, got, want)
            assert lo[m] == 7.0 and hi[m + 1] == 7.0


@pytest.mark.parametrize("order", [1, 2, 3])
def test_ball_range_encloses_mpmath(order: int) -> None:
    """``_range`` with ball weights: the model's exact values at points of the unit ball lie
    in it, it is never wider than the box's bound (``_bound1``), narrower for most models,
    and with no weights it is the box's bound."""
    from smap_core.arith.taylor_space import ball_weights

    n = 5
    space = TMSpace(n, order)
    rng = np.random.default_rng(40 + order)
    K = 12
    C = rng.normal(size=(1, space.size, K))
    C[rng.random(size=C.shape) < 0.3] = 0.0
    C[0, :, 0] = 0.0
    C[0, space.index((2, 1, 0, 0, 0)) if order >= 3 else 1, 0] = 1.0  # one monomial alone: its maximum on the ball
    RL = -np.abs(rng.normal(size=(1, K))) * 1e-3
    RH = np.abs(rng.normal(size=(1, K))) * 1e-3
    qi, qj, _ = tk.tables(space)
    sq = np.ascontiguousarray(space.power_index[:, min(order, 2)])
    bw = ball_weights(space)
    points = _ball_points(n, rng, 40)
    narrower = 0
    for r in range(K):
        lo, hi = tk._range(C, RL, RH, 0, r, n, order, qi, qj, sq, bw)
        blo, bhi = tk._bound1(C, RL, RH, 0, r, n, order, qi, qj, sq)
        assert tk._range(C, RL, RH, 0, r, n, order, qi, qj, sq, np.empty(0)) == (blo, bhi)
        assert blo <= lo <= hi <= bhi
        narrower += (hi - lo) < (bhi - blo)
        for x in points:
            p = _poly(space, C[0, :, r], x)
            assert _inside(p + mpmath.mpf(float(RL[0, r])), lo, hi) and _inside(p + mpmath.mpf(float(RH[0, r])), lo, hi), (order, r)
    assert narrower >= K // 2


@pytest.mark.parametrize("robot_name,matrix,order", [("spatial6", "J", 3), ("spatial6", "J", 2), ("spatial6", "A", 3),
                                                      ("spatial7", "J", 2)])
def test_ball_pivot_bounds_enclose_mpmath(robot_name: str, matrix: str, order: int) -> None:
    """``pivot_bounds_compiled(ball=True)``: the exact pivots of ``P A(q) Q`` at points ``q``
    of the ellipsoid inscribed in each box (``x`` in the unit ball, its sphere included) lie
    in the bounds, which are never wider than the box's where those are finite."""
    robot = load_robot(robot_name)
    model = robot.model
    rng = np.random.default_rng(23)
    lo, hi = _boxes(robot, rng, 4, 0.05)
    axes = var_axes(lo, hi)
    space = TMSpace(len(axes), order)
    plo, phi, good = cert.pivot_bounds_compiled(model, lo, hi, order=order, matrix=matrix, ball=True)
    blo, bhi, _ = cert.pivot_bounds_compiled(model, lo, hi, order=order, matrix=matrix)
    fin = np.isfinite(blo) & np.isfinite(bhi)
    assert np.all(plo[fin] >= blo[fin]) and np.all(phi[fin] <= bhi[fin])
    assert np.any((phi - plo)[fin] < (bhi - blo)[fin])
    finite, d = _pivots_inside(model, matrix, space, lo, hi, axes, plo, phi, good, lambda: _ball_points(len(axes), rng, 3)[:5])
    assert finite > 0.9 * len(lo) * 5 * d


@pytest.mark.parametrize("order", [1, 2, 3])
def test_sincos_of_variables_is_sincos_bit_for_bit(order: int) -> None:
    """``tm_tape.sincos_of_variables`` (the affine branch's arithmetic compiled) gives the
    bits of ``taylor_ops.sincos(variables(...))``: coefficients (signed zeros included) and
    remainders, on boxes of every width, point coordinates and negative centres among them."""
    from smap_core.arith.taylor import variables
    from smap_core.arith.taylor_ops import sincos

    rng = np.random.default_rng(60 + order)
    B, m = 300, 6
    c = rng.uniform(-4.0, 4.0, size=(B, m))
    r = 10.0 ** rng.uniform(-12, 0.5, size=(B, m))
    r[rng.random(size=r.shape) < 0.2] = 0.0
    lo, hi = c - r, c + r
    lo[:, -1] = hi[:, -1] = c[:, -1]
    axes = var_axes(lo, hi)
    space = TMSpace(len(axes), order)
    got = tm_tape.sincos_of_variables(space, lo, hi, axes)
    S, C = sincos(variables(space, lo, hi, var_axes=axes))
    want = (np.moveaxis(S.coeffs, 0, -1), S.rem.lo, S.rem.hi, np.moveaxis(C.coeffs, 0, -1), C.rem.lo, C.rem.hi)
    for g, w in zip(got, want):
        assert g.shape == w.shape
        assert np.array_equal(np.ascontiguousarray(g).view(np.int64), np.ascontiguousarray(w).view(np.int64))


@pytest.mark.parametrize("robot_name", ["planar3", "spatial6", "spatial7"])
def test_common_subexpressions_give_the_same_bits(robot_name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The recorded programs read a repeated operation's earlier result
    (``tm_tape._common_subexpressions``): fewer operations, and on random boxes at order 3
    the same bits as the program that computes every one of them."""
    model = load_robot(robot_name).model
    roots = [0, min(2, model.n)] if model.motion == "spatial" else [0]
    builders = [lambda m: tm_tape.a_matrix_program(m)] + [lambda m, r=r: tm_tape.generalized_jacobian_program(m, r) for r in roots]
    rng = np.random.default_rng(5)
    B = 40
    c = rng.uniform(-1.5, 1.5, (B, model.n))
    w = np.where(np.arange(model.n) < model.n - 1, rng.uniform(0.01, 0.3, (B, model.n)), 0.0)
    axes = list(range(model.n - 1))
    space = TMSpace(len(axes), 3)
    inputs = tm_tape.input_models(space, c - w, c + w, axes)
    for build in builders:
        monkeypatch.setattr(tm_tape, "_PROGRAMS", {})
        short = build(model)
        monkeypatch.setattr(tm_tape, "_PROGRAMS", {})
        monkeypatch.setattr(tm_tape, "_common_subexpressions", lambda rows, outs: (rows, outs))
        full = build(model)
        monkeypatch.undo()
        assert len(short) < len(full)
        with np.errstate(all="ignore"):
            a, b = short.evaluate(space, inputs), full.evaluate(space, inputs)
        for name in a:
            for x, y in zip(a[name], b[name]):
                np.testing.assert_array_equal(x.view(np.int64), y.view(np.int64))
