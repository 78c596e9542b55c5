"""What a stronger criterion proves on the boxes a map keeps, and what it costs per box.

Run:  python benchmarks/bench_subdivision.py [--map data/spatial6-full.h5] [--boxes 3000]
                                             [--criteria pc2,pcs2] [--depths 3,5,7] [--seed 0]

Draws ``--boxes`` boxes of the map's finest level (epsilon-wide: the search's bisection
grid below the stored boxes) by volume: a stored box is drawn with probability
proportional to its volume, then one of the finest-level cells inside it uniformly. The
coordinates the map does not search are held at the search box's value (as the search
evaluates them). For each criterion, and for ``pcs2`` at each ``--depths`` value of its
subdivision depth, prints the fraction of the drawn volume it proves free (overall and
per stored status), its CPU time per box (``time.process_time``) and that time over
``pc2``'s. The floor: the fraction of the drawn volume where the float ``det J*`` changes
sign among the box's corners and 200 uniform random points (a witness of a singularity:
no sound criterion can free those). The estimated map volume after the stronger criterion
is ``map volume x (1 - proven fraction)`` of the search box: an estimate from a sample, the
binomial standard error is printed beside it; merging of full subtrees changes the box
count, never the volume. Last, on the drawn boxes ``pcs2`` leaves, the fraction proven
singular (status 2) by ``probes.proven_singular`` (centre and face centres) and by
``probes.proven_singular_grid`` (3^v grid), beside the fraction witnessed singular.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import smap_core
from smap_core.engine import certificates as cert
from smap_core.engine import probes
from smap_core.engine.boxes import corner_points, var_axes


def finest_widths(smap) -> np.ndarray:
    """Widths of the search's finest boxes: bisect the search box's widest searched side
    until it is at most epsilon (``search.bisect``'s rule). Shape: (n,)."""
    w = np.where(smap.searched, smap.search_upper - smap.search_lower, 0.0)
    while w.max() > smap.epsilon:
        w[int(np.argmax(w))] *= 0.5
    return w


def draw(smap, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``count`` finest-level boxes inside the stored boxes, drawn by volume: ``lo, hi, status``."""
    s = smap.searched
    fine = finest_widths(smap)[s]
    vol = np.prod((smap.upper - smap.lower)[:, s], axis=1)
    pick = rng.choice(len(vol), size=count, p=vol / vol.sum())
    lo, hi = smap.lower[pick].copy(), smap.upper[pick].copy()
    cells = np.maximum(np.rint((hi - lo)[:, s] / fine).astype(np.int64), 1)
    start = lo[:, s] + rng.integers(0, cells) * fine
    lo[:, s], hi[:, s] = start, start + fine
    lo[:, ~s] = hi[:, ~s] = smap.search_lower[~s]
    return lo, hi, smap.status[pick]


def witnessed(robot, lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator, points: int = 200) -> np.ndarray:
    """Float ``det J*`` changes sign among the corners and ``points`` random points. Shape: (B,)."""
    pts = np.concatenate([corner_points(lo, hi, var_axes(lo, hi)), lo[:, None] + rng.random((len(lo), points, lo.shape[1])) * (hi - lo)[:, None]], axis=1)
    det = robot.det_generalized_jacobian(pts.reshape(-1, lo.shape[1])).reshape(pts.shape[:2])
    return (det.max(axis=1) > 0) & (det.min(axis=1) < 0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", default="data/spatial6-full.h5")
    ap.add_argument("--boxes", type=int, default=3000)
    ap.add_argument("--criteria", default="pc2,pcs2")
    ap.add_argument("--depths", default=str(cert.SUBDIVISION_DEPTH), help="subdivision depths of pcs2 to measure")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)
    np.seterr(all="ignore")
    smap = smap_core.load_map(args.map)
    robot = smap_core.load_robot(smap.robot)
    model = robot.model
    rng = np.random.default_rng(args.seed)
    lo, hi, status = draw(smap, args.boxes, rng)
    s = smap.searched
    total = float(np.prod((smap.search_upper - smap.search_lower)[s]))
    map_volume = float(np.sum(np.prod((smap.upper - smap.lower)[:, s], axis=1))) / total
    floor = witnessed(robot, lo, hi, rng)
    print(f"{args.map}: criterion {smap.criterion}, epsilon {smap.epsilon}, map volume {100 * map_volume:.1f} % of the search box")
    print(f"{args.boxes} finest-level boxes drawn by volume (seed {args.seed}), stored status "
          + ", ".join(f"{k}: {int(np.sum(status == k))}" for k in np.unique(status)))
    print(f"witnessed singular (float sign change, corners + 200 points): {100 * floor.mean():.1f} % of the drawn volume "
          f"-> floor about {100 * map_volume * floor.mean():.1f} % of the search box")
    runs = []
    for name in args.criteria.split(","):
        if name == "pcs2":
            runs += [(f"pcs2 depth {d}", lambda m, a, b, d=int(d): cert.pcs(m, a, b, order=2, depth=d)) for d in args.depths.split(",")]
        else:
            runs.append((name, cert.CRITERIA[name]))
    base_time = None
    print("| criterion | proves (of the drawn volume) | status 0 | status 2 | proven but witnessed | CPU ms / box | / pc2 | est. map volume |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for label, fn in runs:
        fn(model, lo[:4], hi[:4])  # compile / load the kernels
        t0 = time.process_time()
        ok = fn(model, lo, hi)
        dt = (time.process_time() - t0) / len(lo)
        if label == "pc2":
            base_time = dt
        p = float(ok.mean())
        se = float(np.sqrt(p * (1 - p) / len(ok)))
        per = {k: float(ok[status == k].mean()) if np.any(status == k) else float("nan") for k in (0, 2)}
        ratio = f"{dt / base_time:.1f}" if base_time else "-"
        print(f"| {label} | {100 * p:.1f} % | {100 * per[0]:.1f} % | {100 * per[2]:.1f} % | {int(np.sum(ok & floor))} | {1e3 * dt:.3f} | {ratio} | "
              f"{100 * map_volume * (1 - p):.1f} % +- {100 * map_volume * se:.1f} |")
        if label.startswith("pcs2"):
            left = ~ok
    if "pcs2" in args.criteria.split(",") and left.any():
        det = robot.det_generalized_jacobian
        t0 = time.process_time()
        a = probes.proven_singular(model, lo[left], hi[left], det)
        ta = (time.process_time() - t0) / left.sum()
        t0 = time.process_time()
        b = probes.proven_singular_grid(model, lo[left], hi[left], det)
        tb = (time.process_time() - t0) / left.sum()
        print(f"boxes the last pcs2 leaves: {int(left.sum())} ({100 * left.mean():.1f} % of the drawn volume), witnessed singular "
              f"{100 * floor[left].mean():.1f} %; proven singular by proven_singular {100 * a.mean():.1f} % ({1e3 * ta:.2f} ms / box), "
              f"by proven_singular_grid {100 * b.mean():.1f} % ({1e3 * tb:.2f} ms / box)")


if __name__ == "__main__":
    main()
