"""Map queries: distance and segment tests, ours against brute-force numpy (paper eq. 18-22).

Usage: ``python benchmarks/bench_query.py [--queries 100000] [--brute 300]``

The map is synthetic (``smap_core.maps.smap.synthetic_map``): ~200,000 dyadic boxes of a
curved sheet in [0, 1]^5 (epsilon 0.07, seed 8), the structure of a branch-and-bound
map.  Queries are uniform in the search box; segments start uniform and have a random
direction and a length uniform in [0, 0.25] (the planner's beta_max).  The brute-force
baselines are numpy versions of the paper's formulas over every box (eq. 18-19 for the
distance, eq. 20-22 for segments), timed per query on ``--brute`` queries.  Targets of the
query layer: >= 100,000 distances/s batched, < 100 us for one; >= 20,000 segments/s
batched, < 300 us for one.  Everything runs on the cores numba sees (2 here).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from smap_core.maps.query import HAVE_NUMBA, brute_distance, brute_segment
from smap_core.maps.smap import synthetic_map


def _rate(fn, count: int, repeat: int = 3) -> float:
    """Best-of-``repeat`` seconds per item of ``fn()`` over ``count`` items."""
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best / count


def _cpu(fn, count: int) -> float:
    """Process CPU seconds (all threads) per item of ``fn()``: robust to other load on the machine."""
    t = time.process_time()
    fn()
    return (time.process_time() - t) / count


def _single(fn, items, limit: int = 3000) -> float:
    """Median seconds of one call ``fn(item)`` from Python."""
    times = []
    for item in items[:limit]:
        t = time.perf_counter()
        fn(*item)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--queries", type=int, default=100_000)
    parser.add_argument("--brute", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    t0 = time.perf_counter()
    smap = synthetic_map(5, epsilon=0.07, seed=8)
    t_map = time.perf_counter() - t0
    t0 = time.perf_counter()
    _ = smap.index
    t_index = time.perf_counter() - t0
    lo, hi = smap.lower, smap.upper
    rng = np.random.default_rng(args.seed)
    q = rng.uniform(0, 1, (args.queries, 5))
    direction = rng.normal(size=q.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    qb = q + direction * rng.uniform(0, 0.25, (len(q), 1))
    # warm up the compiled kernels (serial and parallel)
    smap.distance(q[:300]), smap.distance(q[0]), smap.distance(q[:300], "sphere")
    smap.segment_intersects(q[:300], qb[:300]), smap.segment_intersects(q[0], qb[0])
    smap.segment_intersects(q[:300], qb[:300], "paper")

    nb = args.brute
    checks = {
        "exact distance": np.allclose(smap.distance(q[:nb]), brute_distance(q[:nb], lo, hi), atol=1e-12),
        "sphere distance": np.allclose(smap.distance(q[:nb], "sphere"), brute_distance(q[:nb], lo, hi, "sphere"),
                                       atol=1e-12),
        "exact segment": np.array_equal(smap.segment_intersects(q[:nb], qb[:nb]),
                                        brute_segment(q[:nb], qb[:nb], lo, hi)),
        "paper segment": np.array_equal(smap.segment_intersects(q[:nb], qb[:nb], "paper"),
                                        brute_segment(q[:nb], qb[:nb], lo, hi, "paper")),
    }
    # brute force, per query (one query against all boxes at a time, as the paper's formulas)
    brute_d = _rate(lambda: [brute_distance(q[i:i + 1], lo, hi, "sphere") for i in range(nb)], nb, 1)
    brute_de = _rate(lambda: [brute_distance(q[i:i + 1], lo, hi) for i in range(nb)], nb, 1)
    brute_s = _rate(lambda: brute_segment(q[:nb], qb[:nb], lo, hi, "paper"), nb, 1)
    brute_se = _rate(lambda: brute_segment(q[:nb], qb[:nb], lo, hi), nb, 1)
    n = len(q)
    cpu = {"distance exact, batched": _cpu(lambda: smap.distance(q), n),
           "distance sphere (eq. 18-19), batched": _cpu(lambda: smap.distance(q, "sphere"), n),
           "segment exact, batched": _cpu(lambda: smap.segment_intersects(q, qb), n),
           "segment paper (eq. 20-22), batched": _cpu(lambda: smap.segment_intersects(q, qb, "paper"), n)}
    rows = [
        ("distance exact, batched", _rate(lambda: smap.distance(q), n), brute_de, 1 / 100_000),
        ("distance sphere (eq. 18-19), batched", _rate(lambda: smap.distance(q, "sphere"), n), brute_d, 1 / 100_000),
        ("distance exact, one query", _single(smap.distance, [(x,) for x in q]), brute_de, 100e-6),
        ("distance sphere, one query", _single(lambda x: smap.distance(x, "sphere"), [(x,) for x in q]), brute_d,
         100e-6),
        ("segment exact, batched", _rate(lambda: smap.segment_intersects(q, qb), n), brute_se, 1 / 20_000),
        ("segment paper (eq. 20-22), batched", _rate(lambda: smap.segment_intersects(q, qb, "paper"), n), brute_s,
         1 / 20_000),
        ("segment exact, one segment", _single(smap.segment_intersects, list(zip(q, qb))), brute_se, 300e-6),
        ("segment paper, one segment", _single(lambda a, b: smap.segment_intersects(a, b, "paper"),
                                               list(zip(q, qb))), brute_s, 300e-6),
    ]
    hits = smap.segment_intersects(q, qb)
    print(f"map: {len(smap)} boxes in 5-D (synthetic sheet, built in {t_map:.2f} s, index {t_index:.2f} s); "
          f"{n} queries; {hits.mean():.1%} of the segments meet the map; cores {os.cpu_count()}; "
          f"numba {'yes' if HAVE_NUMBA else 'NO'}")
    print("agreement with brute force on", nb, "queries:", ", ".join(f"{k} {'ok' if v else 'FAIL'}"
                                                                     for k, v in checks.items()))
    print()
    print(f"| {'query':<38} | {'ours, wall':>12} | {'per second':>11} | {'CPU per item':>12} | {'brute numpy':>12} | "
          f"{'ratio':>7} | {'target':>10} | met |")
    print(f"|{'-' * 40}|{'-' * 14}|{'-' * 13}|{'-' * 14}|{'-' * 14}|{'-' * 9}|{'-' * 12}|-----|")
    for name, ours, brute, target in rows:
        c = f"{cpu[name] * 1e6:>9.2f} us" if name in cpu else f"{'-':>12}"
        print(f"| {name:<38} | {ours * 1e6:>9.2f} us | {1 / ours:>11,.0f} | {c} | {brute * 1e6:>9.0f} us | "
              f"{brute / ours:>6.0f}x | {target * 1e6:>7.1f} us | {'yes' if ours <= target else 'NO':>3} |")
    print()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"load average (1 min) at the end: {load:.2f} on {os.cpu_count()} cores; 'CPU per item' sums all threads, "
          f"so an idle machine gives about {os.cpu_count()} / CPU items per second batched")
    print("paper (their map of ~200k boxes, MATLAB): 3 ms per distance, 30 ms per segment")


if __name__ == "__main__":
    main()
