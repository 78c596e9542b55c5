"""How wide a box each criterion proves: proof rates per level of a scenario's bisection tree.

Run:  python benchmarks/bench_levels.py [--scenario spatial6-full] [--boxes 2000] [--levels 8]
                                        [--criteria pj2,pj3,pj2r,pj3r] [--seed 1]
      python benchmarks/bench_levels.py --scenario spatial7-full --boxes 500 --criteria pr2r,pr3r

For the finest level of the scenario's tree (every side at most epsilon) and the
``--levels - 1`` levels above it: ``--boxes`` random nodes of that level (a random path of
bisections from the search box, the search's own widest-side rule), those without a float
sign change among their sample points (the search's pre-pass: ``probes.staged_sign_change``,
or the rank probe for a redundant arm), and per criterion the fraction it proves and its
time per box. ``pj2r`` / ``pj3r`` are ``pj`` with ``J*`` in the frame of body 2
(``certificates.rooted``); the other names are ``certificates.CRITERIA``'s. One process.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from smap_core.engine import certificates as cert
from smap_core.engine import probes, search
from smap_core.engine.request import MapRequest


def criterion(name: str):
    if name in ("pj2r", "pj3r"):
        return lambda model, lo, hi: cert.pj(model, lo, hi, order=int(name[2]), root=cert.rooted(model))
    return cert.CRITERIA[name]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="spatial6-full")
    ap.add_argument("--boxes", type=int, default=2000)
    ap.add_argument("--levels", type=int, default=8)
    ap.add_argument("--criteria", default="pj2,pj3,pj2r,pj3r")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    p = MapRequest.from_scenario(args.scenario).prepare().problem
    ev = search.make_evaluator(p)
    model = ev.robot.model
    rng = np.random.default_rng(args.seed)
    lo, hi = p.lower[None].astype(float), p.upper[None].astype(float)
    finest = 0
    while search._widest(lo, hi, p.searched)[1][0] > p.epsilon:
        lo, hi = search.bisect(lo, hi, p.searched)
        lo, hi = lo[:1], hi[:1]
        finest += 1
    names = args.criteria.split(",")
    print(f"{args.scenario}: the finest level is {finest} bisections below the search box")
    print("| level | widest side (rad) | no float sign change | " + " | ".join(f"`{n}` proves (ms/box)" for n in names) + " |")
    print("| --- | ---: | ---: | " + " | ".join("---:" for _ in names) + " |")
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        for depth in range(finest, finest - args.levels, -1):
            lo = np.repeat(p.lower[None].astype(float), args.boxes, 0)
            hi = np.repeat(p.upper[None].astype(float), args.boxes, 0)
            for _ in range(depth):
                lo2, hi2 = search.bisect(lo, hi, p.searched)
                pick = 2 * np.arange(args.boxes) + rng.integers(0, 2, args.boxes)
                lo, hi = lo2[pick], hi2[pick]
            if ev.rank:
                sign = probes.rank_sign_change(lo, hi, ev.robot.generalized_jacobian)
            else:
                sign = probes.staged_sign_change(lo, hi, ev.robot.det_generalized_jacobian, np.zeros(len(p.lower), np.int64))
            a, b = lo[~sign], hi[~sign]
            cells = []
            for n in names:
                f = criterion(n)
                f(model, a[:4], b[:4])  # load the kernels
                t = time.perf_counter()
                ok = f(model, a, b)
                cells.append(f"{100 * ok.mean():.1f} % ({(time.perf_counter() - t) / max(len(a), 1) * 1e3:.3f})")
            width = search._widest(lo[:1], hi[:1], p.searched)[1][0]
            print(f"| {depth} | {width:.3f} | {100 * (~sign).mean():.1f} % | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
