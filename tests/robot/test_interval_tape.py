"""The recorded interval program (``smap_core.robot.interval_tape``): rigour of each replayed
operation against mpmath, and agreement with the generic robot code it records."""

from __future__ import annotations

import mpmath
import numpy as np
import pytest

import smap_core
from smap_core.robot import dynamics, interval_tape
from smap_core.arith.interval import Interval

NAMES = ("M_b", "M_bm", "J_b", "J_m")


def _replay_mpmath(prog: interval_tape.Program, q: np.ndarray) -> list:
    """The program's exact real values at the point ``q`` (mpmath, 60 digits), op by op."""
    ops = interval_tape
    with mpmath.workdps(60):
        v = [mpmath.cos(mpmath.mpf(float(x))) for x in q] + [mpmath.sin(mpmath.mpf(float(x))) for x in q]
        for o, a, b, c in zip(prog.op, prog.a, prog.b, prog.c):
            c = mpmath.mpf(float(c))
            if o == ops.ADD:
                r = v[a] + v[b]
            elif o == ops.SUB:
                r = v[a] - v[b]
            elif o == ops.MUL:
                r = v[a] * v[b]
            elif o == ops.SQR:
                r = v[a] * v[a]
            elif o == ops.NEG:
                r = -v[a]
            elif o == ops.ADDC:
                r = v[a] + c
            elif o == ops.MULC:
                r = v[a] * c
            elif o == ops.CSUB:
                r = c - v[a]
            else:
                assert o == ops.CONST
                r = c
            v.append(r)
        return [v[s] for s in prog.out]


def _program(name: str) -> tuple[smap_core.Robot, interval_tape.Program]:
    robot = smap_core.load_robot(name)
    return robot, interval_tape.record(lambda q: dynamics.system_matrices(robot.model, q), robot.n)


@pytest.mark.parametrize("name", ["planar3", "spatial6"])
def test_replay_encloses_the_exact_values_of_the_program(name):
    """At point boxes, every output interval contains the exact (60-digit) value of the
    recorded operations: the compiled replay rounds every step outward."""
    robot, prog = _program(name)
    op_kinds = set(prog.op.tolist())
    assert {interval_tape.ADD, interval_tape.SUB, interval_tape.MUL, interval_tape.MULC} <= op_kinds
    q = np.random.default_rng(3).uniform(robot.lower, robot.upper, (6, robot.n))
    flat_lo, flat_hi = [], []
    out = prog.evaluate(Interval(q, q))
    for nm in NAMES:
        flat_lo.append(out[nm].lo.reshape(len(q), -1))
        flat_hi.append(out[nm].hi.reshape(len(q), -1))
    lo, hi = np.concatenate(flat_lo, axis=1), np.concatenate(flat_hi, axis=1)
    for i, x in enumerate(q):
        exact = _replay_mpmath(prog, x)
        for j, e in enumerate(exact):
            assert mpmath.mpf(float(lo[i, j])) <= e <= mpmath.mpf(float(hi[i, j])), (i, j)


@pytest.mark.parametrize("name", ["planar3", "spatial6"])
def test_replay_agrees_with_the_generic_code(name):
    """The program is the generic code: at points it gives the float values; on boxes it
    encloses sampled values and is as tight as the vectorized interval path."""
    robot, prog = _program(name)
    rng = np.random.default_rng(5)
    c = rng.uniform(robot.lower, robot.upper, (500, robot.n))
    w = rng.uniform(0.0, 0.05, c.shape)
    floats = dynamics.system_matrices(robot.model, c)
    point = prog.evaluate(Interval(c, c))
    boxes = prog.evaluate(Interval(c - w, c + w))
    ref = dynamics.system_matrices(robot.model, Interval(c - w, c + w))
    pts = c[:, None] + w[:, None] * rng.uniform(-1.0, 1.0, (500, 16, robot.n))
    sampled = dynamics.system_matrices(robot.model, pts)
    for nm in NAMES:
        f, p, b, r, s = (getattr(floats, nm), point[nm], boxes[nm], getattr(ref, nm), getattr(sampled, nm))
        assert p.shape == b.shape == r.shape == f.shape
        scale = max(1.0, float(np.max(np.abs(f))))
        assert np.all(p.lo <= p.hi) and np.max(p.hi - p.lo) < 1e-12 * scale
        assert np.max(np.abs(p.mid() - f)) < 1e-12 * scale, nm
        assert np.all((b.lo[:, None] <= s) & (s <= b.hi[:, None])), nm
        width, ref_width = b.hi - b.lo, r.hi - r.lo
        assert np.all(width <= ref_width * (1 + 1e-9) + 1e-15 * scale), nm


def test_recorded_operations_match_the_interval_class():
    """Each operation kind, on random boxes of every sign pattern: the replay equals the
    ``Interval`` operation bit for bit, except squares (``x * x``), which are the tighter
    interval square."""

    def fn(q):
        c, s = q.cos(), q.sin()
        a, b = c[0], s[1]
        return {"out": interval_tape.TapeArray._stack([a + b, a - b, a * b, -a, a + 2.5, a - 0.75, 1.5 - a, 3.0 * b, a * a, np.asarray(0.125)], axis=0)}

    prog = interval_tape.record(fn, 2)
    assert set(prog.op.tolist()) == set(range(9))
    rng = np.random.default_rng(7)
    centre = rng.uniform(-4.0, 4.0, (2000, 2))
    radius = rng.uniform(0.0, 1.0, centre.shape) * rng.choice([0.0, 1e-9, 1.0], size=centre.shape)
    Q = Interval(centre - radius, centre + radius)
    got = prog.evaluate(Q)["out"]
    C, S = Q.cos(), Q.sin()
    a, b = C[:, 0], S[:, 1]
    want = [a + b, a - b, a * b, -a, a + 2.5, a - 0.75, 1.5 - a, b * 3.0]
    for k, w in enumerate(want):
        assert np.array_equal(got.lo[:, k], w.lo) and np.array_equal(got.hi[:, k], w.hi), k
    sq, prod = got[:, 8], a * a
    assert np.all(sq.lo >= prod.lo) and np.all(sq.hi <= prod.hi) and np.all(sq.lo >= 0.0)
    assert np.all(got.lo[:, 9] == 0.125) and np.all(got.hi[:, 9] == 0.125)


def test_bad_shapes_and_foreign_nodes():
    robot, prog = _program("planar3")
    with pytest.raises(ValueError):
        prog.evaluate(Interval(np.zeros((4, 2)), np.zeros((4, 2))))
    empty = prog.evaluate(Interval(np.zeros((0, 3)), np.zeros((0, 3))))
    assert empty["M_b"].shape == (0, 3, 3)
    r1, r2 = interval_tape._Recorder(2), interval_tape._Recorder(2)
    with pytest.raises(ValueError):
        interval_tape.Node(r1, 0) + interval_tape.Node(r2, 0)


@pytest.mark.parametrize("name", ["planar3", "spatial6"])
def test_shared_and_reused_slots_give_the_bits_of_one_slot_per_row(name):
    """``Program.physical``: the replay without repeated rows and in reused slots writes no
    row's result over one of its operands, needs a fraction of the slots, and gives every
    output bit for bit as the replay of every row with one slot per row (the numbering
    ``2 n + row``), boxes of width 0 and wider, across blocks."""
    robot, prog = _program(name)
    op, pa, pb, const, dst, out, n_phys = prog.physical()
    assert not np.any((dst == pa) | (dst == pb))
    assert n_phys < prog.n_slots / 4
    assert len(op) < 0.95 * len(prog.op)  # repeated rows dropped
    rng = np.random.default_rng(5)
    B = 3 * interval_tape.BLOCK + 5
    c = rng.uniform(robot.lower, robot.upper, (B, robot.n))
    w = rng.uniform(0.0, 0.2, (B, robot.n)) * (np.arange(B) % 2 == 0)[:, None]
    Q = Interval(c - w, c + w)
    C, S = Q.cos(), Q.sin()
    lo = np.ascontiguousarray(np.concatenate([C.lo, S.lo], axis=1))
    hi = np.ascontiguousarray(np.concatenate([C.hi, S.hi], axis=1))
    got, want = [(np.empty((B, len(out))), np.empty((B, len(out)))) for _ in range(2)]
    interval_tape._run(op, pa, pb, const, dst, out, n_phys, lo, hi, *got)
    one = 2 * robot.n + np.arange(len(prog.op), dtype=np.int64)
    interval_tape._run(prog.op, prog.a, prog.b, prog.c, one, prog.out, prog.n_slots, lo, hi, *want)
    for g, x in zip(got, want):
        assert np.array_equal(g.view(np.int64), x.view(np.int64))


def test_a_matrix_is_the_blocks_of_system_matrices():
    """``interval_tape.a_matrix``: ``[[M_b, M_bm], [J_b, J_m]]`` of ``system_matrices``, bit for bit."""
    robot = smap_core.load_robot("spatial6")
    rng = np.random.default_rng(8)
    c = rng.uniform(robot.lower, robot.upper, (40, robot.n))
    Q = Interval(c - 0.05, c + 0.05)
    sm = interval_tape.system_matrices(robot.model, Q)
    A = interval_tape.a_matrix(robot.model, Q)
    for part in ("lo", "hi"):
        ref = np.block([[getattr(sm.M_b, part), getattr(sm.M_bm, part)], [getattr(sm.J_b, part), getattr(sm.J_m, part)]])
        assert np.array_equal(getattr(A, part).view(np.int64), ref.view(np.int64))
