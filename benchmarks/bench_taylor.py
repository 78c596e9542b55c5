"""Taylor-model throughput: products, sin/cos, matrix products and determinants.

Run: ``python benchmarks/bench_taylor.py [--quick] [--pa]``.  Prints one table: for each
operation the batch, the minimum CPU time (``time.process_time``, robust on a shared
machine) over repeats and the throughput in Taylor models (results) per second.  All
operations include the rigorous remainder.  The ``pa`` block is the hot path of the
default criterion: order 2, ``(1024, 3, 3)`` models in 5 variables (the spatial robot),
then ``certificates.pa`` itself on 1024 boxes of ``spatial6`` and ``planar3`` (``--pa`` runs
only that block).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from smap_core.arith.taylor import TMSpace, TaylorModel, variables


def _random_tm(space: TMSpace, shape: tuple[int, ...], rng: np.random.Generator) -> TaylorModel:
    c = rng.normal(size=(space.size,) + shape) * 0.5 ** space.degree.reshape((-1,) + (1,) * len(shape))
    e = np.full(shape, 1e-12)
    return TaylorModel._make(space, c, -e, e)


def _time(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up (tables, caches, numba compilation)
    ts = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        ts.append(time.process_time() - t0)
    return float(np.min(ts))


def _fresh(x: TaylorModel) -> TaylorModel:
    """The same model without memoized summaries (as a fresh result would be)."""
    return TaylorModel._make(x.space, x.coeffs, x.rem.lo, x.rem.hi)


def _pa_rows(reps: int, rng: np.random.Generator) -> list[tuple[str, str, float, float]]:
    import smap_core
    from smap_core.engine import certificates

    rows = []
    sp = TMSpace(5, 2)
    a, b = _random_tm(sp, (1024, 3, 3), rng), _random_tm(sp, (1024, 3, 3), rng)
    F = rng.normal(size=(1024, 3, 3))
    v = [_random_tm(sp, (1024, 3), rng) for _ in range(3)]
    for name, fn in (
        ("pa: mul (1024,3,3) n=5 k=2", lambda: _fresh(a) * _fresh(b)),
        ("pa: add (1024,3,3) n=5 k=2", lambda: _fresh(a) + _fresh(b)),
        ("pa: tm * float (1024,3,3)", lambda: _fresh(a) * F),
        ("pa: stack 3 x (1024,3)", lambda: TaylorModel._stack(v, axis=-1)),
        ("pa: bound (1024,3,3)", lambda: a.bound()),
        ("pa: reciprocal (1024,3,3)", lambda: (_fresh(a) + 10.0).reciprocal()),
        ("pa: tm @ float (1024,3,3)", lambda: _fresh(a) @ F),
    ):
        t = _time(fn, reps * 5)
        rows.append((name, "1024x9", t, 1024 * 9 / t))
    for robot in ("spatial6", "planar3"):
        r = smap_core.load_robot(robot)
        rr = np.random.default_rng(0)
        c = rr.uniform(r.lower * 0.5, r.upper * 0.5, (1024, r.n))
        lo, hi = c - 0.01, c + 0.01
        if r.task_dim == 6:
            lo[:, -1] = hi[:, -1] = 0.0  # the last joint is held
        t = _time(lambda: certificates.pa(r.model, lo, hi, order=2), reps)
        rows.append((f"certificates.pa order 2, {robot}", "1024", t, 1024 / t))
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    ap.add_argument("--pa", action="store_true", help="only the pa hot-path block")
    args = ap.parse_args(argv)
    reps = 3 if args.quick else 7
    rng = np.random.default_rng(0)
    rows: list[tuple[str, str, float, float]] = []
    rows += _pa_rows(reps, rng)
    if args.pa:
        _print(rows)
        return

    for n, k in ((5, 3), (6, 3), (6, 2), (6, 1)):
        sp = TMSpace(n, k)
        a, b = _random_tm(sp, (10_000,), rng), _random_tm(sp, (10_000,), rng)
        t = _time(lambda: a * b, reps)
        rows.append((f"mul  n={n} k={k} (P={sp.size})", "10000", t, 10_000 / t))
    sp = TMSpace(5, 3)
    a, b = _random_tm(sp, (10_000,), rng), _random_tm(sp, (10_000,), rng)
    t = _time(lambda: a + b, reps)
    rows.append(("add  n=5 k=3", "10000", t, 10_000 / t))

    lo = rng.uniform(-3, 3, size=(1000, 5))
    q = variables(sp, lo, lo + 0.1)
    gen = q * q[..., ::-1]  # not affine: general sin/cos path

    def fresh_sin(x: TaylorModel) -> Callable[[], object]:
        return lambda: TaylorModel._make(x.space, x.coeffs, x.rem.lo, x.rem.hi).sin()  # no memo

    t = _time(fresh_sin(q), reps)
    rows.append(("sin+cos affine q_j, n=5 k=3", "1000x5", t, 5000 / t))
    t = _time(fresh_sin(gen), reps)
    rows.append(("sin+cos general, n=5 k=3", "1000x5", t, 5000 / t))

    for d in (3, 6):
        A, B = _random_tm(sp, (1000, d, d), rng), _random_tm(sp, (1000, d, d), rng)
        t = _time(lambda: A @ B, reps)
        rows.append((f"matmul {d}x{d} @ {d}x{d}, n=5 k=3", "1000", t, 1000 / t))
        F = rng.normal(size=(d, d))
        t = _time(lambda: A @ F, reps)
        rows.append((f"matmul {d}x{d} @ float, n=5 k=3", "1000", t, 1000 / t))
    for n, k in ((5, 3), (6, 3)):
        spd = TMSpace(n, k)
        M = _random_tm(spd, (1000, 6, 6), rng)
        t = _time(lambda: M.det(), max(1, reps // 2))
        rows.append((f"det 6x6, n={n} k={k}", "1000", t, 1000 / t))

    _print(rows)


def _print(rows: list[tuple[str, str, float, float]]) -> None:
    w = max(len(r[0]) for r in rows)
    print(f"{'operation':<{w}}  {'batch':>7}  {'cpu [ms]':>10}  {'results/s':>12}")
    for name, batch, t, thr in rows:
        print(f"{name:<{w}}  {batch:>7}  {t * 1e3:>10.2f}  {thr:>12,.0f}")


if __name__ == "__main__":
    main()
