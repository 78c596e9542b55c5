"""How often ``pj3`` proves the whole robot's attempts, by level and by the box's reach.

Run:  python benchmarks/bench_reach.py [--seed 0] [--parts 4]

Searches ``--parts`` random parts of ``spatial6-full`` (``bench_parts.py``'s: 2^14 initial
boxes in tasks of 64) with ``pcs3r`` trying every box (``certificates.REACH_RADIUS`` and
``REACH_FINEST`` set so that no box is left untried), records every ``pj`` test the cascade
runs outside the subdivision, and prints, per level of the bisection tree (the box's
half-diagonal), the fraction proven in bins of ``certificates.reach`` (from the float
``det J*`` at the box's sample points). The table of "Tests spent where they are likely
to prove" in benchmarks/RESULTS.md comes from this script.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from bench_parts import whole_robot_parts
from smap_core.engine import certificates as cert
from smap_core.engine import probes, search

BINS = [0.0, 1.0, 1.1, 1.2, 1.35, 1.5, 2.0, 3.0, np.inf]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--parts", type=int, default=4)
    args = ap.parse_args()
    base, tasks = whole_robot_parts(args.seed, args.parts)
    records: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    inside = [False]
    pj, subdivided = cert.pj, cert.subdivided

    def recorded_pj(model, lo, hi, **kw):
        ok = pj(model, lo, hi, **kw)
        if not inside[0]:
            records.append((lo.copy(), hi.copy(), ok.copy()))
        return ok

    def marked_subdivided(*a, **kw):
        inside[0] = True
        try:
            return subdivided(*a, **kw)
        finally:
            inside[0] = False

    cert.pj, cert.subdivided = recorded_pj, marked_subdivided
    cert.REACH_RADIUS, cert.REACH_FINEST = np.inf, 0.0
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        ev = search.make_evaluator(base)
        search.warm(ev)
        records.clear()
        for t in tasks:
            search.search_task(base, int(t), ev)
    lo = np.concatenate([r[0] for r in records])
    hi = np.concatenate([r[1] for r in records])
    ok = np.concatenate([r[2] for r in records])
    pts = probes.sample_points(lo, hi)
    det = ev.robot.det_generalized_jacobian(pts.reshape(-1, pts.shape[-1])).reshape(len(lo), -1)
    reach = cert.reach(det, int(np.count_nonzero(base.searched)))
    rho = np.round(0.5 * np.linalg.norm(hi - lo, axis=1), 3)
    print(f"{args.parts} parts, seed {args.seed} (tasks {sorted(int(t) for t in tasks)}): {len(lo):,} tests outside the subdivision")
    heads = [f"< {BINS[1]:g}"] + [f"{a:g}-{b:g}" for a, b in zip(BINS[1:-1], BINS[2:-1])] + [f">= {BINS[-2]:g}"]
    print("| half-diagonal | boxes | proven | " + " | ".join(f"reach {h}" for h in heads) + " |")
    print("| --- | ---: | ---: | " + " | ".join("---:" for _ in heads) + " |")
    for r in np.unique(rho):
        g = rho == r
        cells = []
        for a, b in zip(BINS[:-1], BINS[1:]):
            h = g & (reach >= a) & (reach < b)
            cells.append(f"{100 * ok[h].mean():.0f} % ({h.sum():,})" if h.any() else "-")
        print(f"| {r:.3f} rad | {g.sum():,} | {100 * ok[g].mean():.0f} % | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
