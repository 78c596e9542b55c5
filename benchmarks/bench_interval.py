"""Throughput of smap's interval arithmetic against mpmath's ``iv`` context (and pyinterval).

Run: ``python benchmarks/bench_interval.py`` (options: ``--n`` elements, default 1e6;
``--sample`` elements timed in mpmath, default 20,000; ``--repeat``; ``--clock cpu|wall``,
default ``cpu``; ``--threads`` for the compiled kernels, default 1).

smap's elementwise operations on large arrays run in compiled numba kernels
(``smap_core.arith.interval_kernels``, bit-identical to the numpy kernels); the column
"smap numpy" times the same operations with them switched off
(``interval.COMPILED_MIN_SIZE = None``), i.e. the numpy path, for comparison.

Clock: the machine this runs on is often shared and loaded, so by default every timing
(smap and mpmath alike) is process CPU time (``time.process_time``), which a loaded
machine inflates far less than wall time; ``--clock wall`` uses ``time.perf_counter``.
With ``--threads`` > 1 the CPU time of all threads is counted (so CPU-time rates do not
improve with threads; use ``--clock wall`` on an idle machine to see the speed-up).

Each operation runs on the same random inputs in every library: intervals with
midpoints in [-3, 3] and radii in [0, 0.5] (so that many straddle 0).  smap runs on the
full ``n``-element arrays (best of ``--repeat``); mpmath ``iv`` (53-bit precision, one
Python call per element) is timed on the first ``--sample`` elements and its rate is
scaled to elements per second, which is linear in the count (best of ``--repeat`` too).  The 6x6 product counts
output elements: ``n / 36`` matrix products of ``6 x 6`` interval matrices, in mpmath
``iv.matrix`` products on a subsample of matrices.  pyinterval is timed the same way as
mpmath if it imports; otherwise a note says why it is skipped.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from smap_core.arith import interval as smap_interval
from smap_core.arith import interval_kernels
from smap_core.arith.interval import Interval, matmul

_CLOCK: Callable[[], float] = time.process_time


def _best_time(f: Callable[[], Any], repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t = _CLOCK()
        f()
        best = min(best, _CLOCK() - t)
    return best


def _inputs(rng: np.random.Generator, n: int) -> tuple[Interval, Interval]:
    c = rng.uniform(-3.0, 3.0, (2, n))
    r = rng.uniform(0.0, 0.5, (2, n))
    return Interval(c[0] - r[0], c[0] + r[0]), Interval(c[1] - r[1], c[1] + r[1])


def _mpmath_rates(X: Interval, Y: Interval, A: Interval, B: Interval, sample: int, n_mat: int,
                  repeat: int) -> dict[str, float]:
    from mpmath import iv

    iv.prec = 53
    xs = [iv.mpf([lo, hi]) for lo, hi in zip(X.lo[:sample].tolist(), X.hi[:sample].tolist())]
    ys = [iv.mpf([lo, hi]) for lo, hi in zip(Y.lo[:sample].tolist(), Y.hi[:sample].tolist())]

    def to_iv(M: Interval, k: int) -> Any:
        return iv.matrix([[iv.mpf([M.lo[k, i, j], M.hi[k, i, j]]) for j in range(6)] for i in range(6)])

    mats = [(to_iv(A, k), to_iv(B, k)) for k in range(n_mat)]
    ops: dict[str, tuple[Callable[[], Any], int]] = {
        "mul": (lambda: [a * b for a, b in zip(xs, ys)], sample),
        "add": (lambda: [a + b for a, b in zip(xs, ys)], sample),
        "sub": (lambda: [a - b for a, b in zip(xs, ys)], sample),
        "div": (lambda: [a / b for a, b in zip(xs, ys)], sample),
        "square": (lambda: [a**2 for a in xs], sample),
        "sin": (lambda: [iv.sin(a) for a in xs], sample),
        "cos": (lambda: [iv.cos(a) for a in xs], sample),
        "matmul6": (lambda: [a * b for a, b in mats], 36 * n_mat),
    }
    return {name: count / _best_time(f, repeat) for name, (f, count) in ops.items()}


def _pyinterval_rates(X: Interval, Y: Interval, sample: int) -> dict[str, float] | str:
    try:
        from interval import imath
        from interval import interval as pyi
    except ImportError as exc:  # not installable here (crlibm fails to build)
        return f"pyinterval not available ({exc}); skipped"
    xs = [pyi[lo, hi] for lo, hi in zip(X.lo[:sample].tolist(), X.hi[:sample].tolist())]
    ys = [pyi[lo, hi] for lo, hi in zip(Y.lo[:sample].tolist(), Y.hi[:sample].tolist())]
    rates = {}
    t = time.perf_counter()
    _ = [a * b for a, b in zip(xs, ys)]
    rates["mul"] = sample / (time.perf_counter() - t)
    t = time.perf_counter()
    _ = [a + b for a, b in zip(xs, ys)]
    rates["add"] = sample / (time.perf_counter() - t)
    t = time.perf_counter()
    _ = [imath.sin(a) for a in xs]
    rates["sin"] = sample / (time.perf_counter() - t)
    t = time.perf_counter()
    _ = [imath.cos(a) for a in xs]
    rates["cos"] = sample / (time.perf_counter() - t)
    return rates


def main(argv: list[str] | None = None) -> dict[str, dict[str, float]]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000, help="elements per operation")
    parser.add_argument("--sample", type=int, default=20_000, help="elements timed in mpmath/pyinterval")
    parser.add_argument("--repeat", type=int, default=7, help="timings: best of this many")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--clock", choices=["cpu", "wall"], default="cpu",
                        help="cpu: process CPU time (robust on a loaded machine); wall: perf_counter")
    parser.add_argument("--threads", type=int, default=1, help="threads of the compiled kernels")
    args = parser.parse_args(argv)
    global _CLOCK
    _CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    interval_kernels.set_threads(args.threads)

    rng = np.random.default_rng(args.seed)
    n = args.n
    X, Y = _inputs(rng, n)
    n_mat = max(1, n // 36)
    A, B = (Z.reshape(-1)[: n_mat * 36].reshape(n_mat, 6, 6) for Z in _inputs(rng, n_mat * 36))

    ops: dict[str, tuple[Callable[[], Any], int]] = {
        "mul": (lambda: X * Y, n),
        "add": (lambda: X + Y, n),
        "sub": (lambda: X - Y, n),
        "div": (lambda: X / Y, n),
        "square": (lambda: X.square(), n),
        "sin": (lambda: X.sin(), n),
        "cos": (lambda: X.cos(), n),
        "matmul6": (lambda: A @ B, 36 * n_mat),
        "matmul6_midrad": (lambda: matmul(A, B, method="midrad"), 36 * n_mat),
    }
    for f, _ in ops.values():  # compile (or load the cached kernels), settle the allocator
        for _ in range(3):
            f()
    smap_rates = {name: count / _best_time(f, args.repeat) for name, (f, count) in ops.items()}
    min_size = smap_interval.COMPILED_MIN_SIZE
    smap_interval.COMPILED_MIN_SIZE = None
    try:
        numpy_rates = {name: count / _best_time(f, args.repeat) for name, (f, count) in ops.items()}
    finally:
        smap_interval.COMPILED_MIN_SIZE = min_size
    mp_rates = _mpmath_rates(X, Y, A, B, min(args.sample, n), min(n_mat, max(1, args.sample // 36)), args.repeat)
    mp_rates["matmul6_midrad"] = mp_rates["matmul6"]
    py = _pyinterval_rates(X, Y, min(args.sample, n))

    print(f"smap interval throughput, n = {n:,} elements (6x6 products: {n_mat:,} matrices);")
    print(f"mpmath iv timed on {min(args.sample, n):,} elements "
          f"({min(n_mat, max(1, args.sample // 36))} matrices) and scaled to elements/s; "
          f"clock: {args.clock}, best of {args.repeat}; compiled kernels: {args.threads} thread(s)")
    header = (f"{'operation':<16}{'smap [elem/s]':>16}{'smap numpy':>14}{'mpmath iv [elem/s]':>20}"
              f"{'smap / mpmath':>16}{'numpy / mpmath':>16}")
    if isinstance(py, dict):
        header += f"{'pyinterval':>14}{'smap / pyint':>14}"
    print(header)
    for name in ops:
        line = (f"{name:<16}{smap_rates[name]:>16.3e}{numpy_rates[name]:>14.3e}{mp_rates[name]:>20.3e}"
                f"{smap_rates[name] / mp_rates[name]:>15.0f}x{numpy_rates[name] / mp_rates[name]:>15.0f}x")
        if isinstance(py, dict):
            if name in py:
                line += f"{py[name]:>14.3e}{smap_rates[name] / py[name]:>13.0f}x"
            else:
                line += f"{'-':>14}{'-':>14}"
        print(line)
    if not isinstance(py, dict):
        print(py)
    print("smap: default path (compiled kernels for the elementwise operations); smap numpy: the numpy")
    print("kernels (interval.COMPILED_MIN_SIZE = None).  matmul6: inf-sup product (default `@`);")
    print("matmul6_midrad: Rump's midpoint-radius product; both compared with mpmath iv.matrix products.")
    return {"smap": smap_rates, "smap_numpy": numpy_rates, "mpmath": mp_rates}


if __name__ == "__main__":
    main()
