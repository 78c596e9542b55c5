"""Where the explorer's sliders may go and where they start (no viser here).

* ``joint_bounds``: the range of each joint slider, the joint limits intersected with the
  map's search box (an unsearched coordinate keeps its full range).
* ``start_configuration``: the initial sliders, the centre of the region, moved out of the
  map if the centre lies in it (the planner needs a start outside the map).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def joint_bounds(robot: Any, smap: Any) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper), each (n,): joint limits intersected with the map's search box.

    An unsearched coordinate keeps the joint limits; an empty intersection (a map whose
    region lies outside the limits) falls back to the limits.
    """
    lo = np.asarray(robot.lower, dtype=np.float64).copy()
    hi = np.asarray(robot.upper, dtype=np.float64).copy()
    if smap is None:
        return lo, hi
    sl, su = np.asarray(smap.search_lower), np.asarray(smap.search_upper)
    searched = np.asarray(smap.searched, dtype=bool)
    held = sl == su
    ilo, ihi = np.maximum(lo, sl), np.minimum(hi, su)
    use = (searched | held) & (ilo <= ihi)
    lo[use], hi[use] = ilo[use], ihi[use]
    return lo, hi


def start_configuration(robot: Any, smap: Any, *, margin: float = 0.06, samples: int = 256, seed: int = 0,
                        distances: bool = True) -> np.ndarray:
    """The initial configuration (n,): the centre of ``joint_bounds``, or, when the map holds
    it (distance below ``margin``), the seeded random point of the region nearest the centre
    whose distance is at least ``margin`` (the farthest one found if none is).

    ``distances`` False: the centre, without asking the map (its distance index is still
    being built: the explorer's first page does not wait for it)."""
    lo, hi = joint_bounds(robot, smap)
    centre = 0.5 * (lo + hi)
    if smap is not None and smap.held.any():
        centre[smap.held] = smap.search_lower[smap.held]
    if smap is None or len(smap) == 0 or not hasattr(smap, "distance") or not distances:
        return centre
    if float(smap.distance(centre)) >= margin:
        return centre
    rng = np.random.default_rng(seed)
    pts = lo + (hi - lo) * rng.random((samples, len(lo)))
    pts[:, ~smap.searched] = centre[~smap.searched]
    d = smap.distance(pts)
    ok = d >= margin
    if not ok.any():
        return pts[int(np.argmax(d))]
    far = np.linalg.norm(pts - centre, axis=1)
    far[~ok] = np.inf
    return pts[int(np.argmin(far))]
