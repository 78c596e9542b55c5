"""The whole 7-DOF Panda (``spatial7-full``): what the rank criteria prove there, and what the map would cost.

Run:  python benchmarks/bench_spatial7_full.py [--boxes 300] [--points 2000] [--seed 0]

Over panda_joint1 to 6 at their URDF limits (panda_joint7 held at 0):

1. the finest cells of the scenario's search (epsilon 0.2 rad: the search box bisected
   along its widest side until every side is at most 0.2), and boxes of twice, half and a
   quarter of that width, ``--boxes`` of each drawn uniformly: the fraction ``pr2`` and ``pr3``
   prove (``NAMES``: ``J*`` in the spacecraft's frame, and in the frame of body 2), and
   their CPU time per box;
2. ``--points`` configurations drawn uniformly: the smallest singular value of ``J*``
   against the largest (how much of the joint space is near rank loss);
3. a lower bound of the cost of the whole map at epsilon 0.2: where the criterion proves
   (almost) nothing on boxes twice the finest width (item 1 says), the search goes down to
   the finest level everywhere and tries the criterion on every finest cell: at least
   cells x (its time per box) of CPU, and a map of about the volume it fails to prove.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import smap_core
from smap_core.engine import certificates as cert


NAMES = ("pr2", "pr3", "pr2r", "pr3r")
"""The criteria measured: ``pr2`` and ``pr3`` (``J*`` in the spacecraft's frame) and
``pr2r``, ``pr3r`` (the same in the frame of body 2, ``dynamics.rooted_kinematics``)."""


def finest(width: np.ndarray, epsilon: float) -> tuple[np.ndarray, int]:
    """Widths of the finest cells and their number (``search.bisect``'s rule)."""
    w = width.astype(float).copy()
    splits = 0
    while w.max() > epsilon:
        w[int(np.argmax(w))] *= 0.5
        splits += 1
    return w, 2**splits


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--boxes", type=int, default=300)
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)
    np.seterr(all="ignore")
    robot = smap_core.load_robot("spatial7")
    model = robot.model
    rng = np.random.default_rng(args.seed)
    lo_s, hi_s = robot.lower.copy(), robot.upper.copy()
    lo_s[6] = hi_s[6] = 0.0
    cell, cells = finest(hi_s[:6] - lo_s[:6], 0.2)
    print(f"finest cells at epsilon 0.2: {cells:,} of widths {np.round(cell, 3).tolist()} rad")
    print("| box width (of the finest) | criterion | proves | CPU ms / box |")
    print("| --- | --- | --- | --- |")
    times = {}
    for scale in (2.0, 1.0, 0.5, 0.25):
        w = np.r_[cell * scale, 0.0]
        lo = rng.uniform(lo_s, hi_s - w, (args.boxes, 7))
        lo[:, 6] = 0.0
        hi = lo + w
        for name in NAMES:
            fn = cert.CRITERIA[name]
            fn(model, lo[:2], hi[:2])  # load the kernels
            t0 = time.process_time()
            ok = fn(model, lo, hi)
            dt = (time.process_time() - t0) / len(lo)
            times[(scale, name)] = (dt, float(ok.mean()))
            print(f"| {scale:g} | {name} | {100 * ok.mean():.1f} % | {1e3 * dt:.3f} |", flush=True)
    q = rng.uniform(lo_s, hi_s, (args.points, 7))
    s = np.linalg.svd(robot.generalized_jacobian(q), compute_uv=False)
    ratio = s[:, -1] / s[:, 0]
    print(f"sigma_min / sigma_max of J* at {args.points} uniform configurations: median {np.median(ratio):.3g}, "
          + ", ".join(f"below {t:g}: {100 * np.mean(ratio < t):.1f} %" for t in (0.01, 0.03, 0.1)))
    for name in NAMES:
        dt, proven = times[(1.0, name)]
        cpu = cells * dt
        print(f"{name}: whole map at epsilon 0.2 >= {cells:,} criterion calls at the finest level = {cpu / 3600:,.0f} CPU-hours "
              f"({cpu / 3600 / 2:,.0f} h on 2 cores, {cpu / 3600 / 200:,.1f} h on 200), map volume about {100 * (1 - proven):.0f} %")


if __name__ == "__main__":
    main()
