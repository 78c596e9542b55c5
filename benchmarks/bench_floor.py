"""The witnessed floor of a map: how much of its volume holds a float sign change of det J*.

Run:  python benchmarks/bench_floor.py [MAP ...] [--points 64] [--seed 0]
      python benchmarks/bench_floor.py data/planar3.h5 data/spatial6.h5 data/spatial6-full.h5

For every stored box of each map (all of them, not a sample): the float ``det J*`` at the
box's corners and ``--points`` uniform random points inside it (the coordinates the map
does not search held at the search box's value, as the search evaluates them). A box whose
values change sign holds a singular configuration (up to float rounding: a witness, not a
proof), so no sound map on the same grid can leave it out. Prints, per map: the map's
volume, the witnessed volume (the floor), the proven-singular volume (status 2: boxes
proven to hold a zero of det J*), as fractions of the search box, and the witnessed share
of the map's volume. Maps of a redundant arm (rank loss, no sign) are skipped.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from smap_core.engine.boxes import corner_points, var_axes
from smap_core.maps.robot_spec import map_robot
from smap_core.maps.smap import load_map

_CHUNK = 4096
"""Boxes per batch of det J* evaluations."""


def witnessed(robot, lo: np.ndarray, hi: np.ndarray, points: int, rng: np.random.Generator) -> np.ndarray:
    """Per box (B,): whether det J* changes sign among its corners and ``points`` random points."""
    out = np.zeros(len(lo), dtype=bool)
    for s in range(0, len(lo), _CHUNK):
        a, b = lo[s : s + _CHUNK], hi[s : s + _CHUNK]
        pts = np.concatenate([corner_points(a, b, var_axes(a, b)), a[:, None] + rng.random((len(a), points, a.shape[1])) * (b - a)[:, None]], axis=1)
        d = robot.det_generalized_jacobian(pts.reshape(-1, a.shape[1])).reshape(len(a), -1)
        out[s : s + _CHUNK] = (d.max(axis=1) > 0) & (d.min(axis=1) < 0)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("maps", nargs="*", default=["data/planar3.h5", "data/spatial6.h5", "data/spatial6-full.h5"])
    p.add_argument("--points", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    rng = np.random.default_rng(args.seed)
    print("| map | boxes | map volume | witnessed floor | proven singular | witnessed share of the map | seconds |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for path in args.maps:
        smap = load_map(path)
        robot, _ = map_robot(smap, None)
        if robot is None or robot.singularity != "det":
            print(f"| {path} | {len(smap):,} | | (rank loss: no sign to witness) | | | |")
            continue
        t0 = time.perf_counter()
        s = smap.searched
        lo = np.where(s, smap.lower, smap.search_lower)
        hi = np.where(s, smap.upper, smap.search_lower)
        vol = np.prod(np.where(s, smap.upper - smap.lower, 1.0), axis=1)
        total = float(np.prod(np.where(s, smap.search_upper - smap.search_lower, 1.0)))
        w = witnessed(robot, lo, hi, args.points, rng)
        dt = time.perf_counter() - t0
        frac = lambda m: 100.0 * float(vol[m].sum()) / total  # noqa: E731
        share = 100.0 * float(vol[w].sum() / vol.sum()) if len(vol) else 0.0
        print(f"| {path} | {len(smap):,} | {frac(slice(None)):.3f} % | {frac(w):.3f} % | {frac(smap.status == 2):.3f} % | "
              f"{share:.1f} % | {dt:.1f} |", flush=True)


if __name__ == "__main__":
    main()
