"""A small hand-made map of rank J* < 6 for the redundant spatial7 robot (tests only).

Not certified: boxes of a bisection of the region kept while ``sigma_min(J*)`` at the box
centre is below a sampled Lipschitz bound (twice the largest |d sigma_min / dq_i| of 2,000
random configurations, ``smap_core.maps.measure.measure_and_gradient``) times the box's
half widths, stopped once that bound is below ``tol``.  The region is the one around the
real rank-deficient set (panda_joint4 near -0.40; panda_joint5 near 0) with panda_joint4
widened to [-0.55, -0.25] so that a start and the planner's Delta fit beside the set;
panda_joint7 is held at 0 (not searched).  About 1,600 boxes, built in well under a second.
"""

from __future__ import annotations

import numpy as np

REGION_LOWER = np.array([0.0, -np.pi / 2, -0.1, -0.55, 0.0, np.pi / 12, 0.0])
REGION_UPPER = np.array([np.pi / 4, -np.pi / 6, 0.1, -0.25, np.pi / 20, np.pi / 2, 0.0])
START = np.array([0.4, -1.0, 0.0, -0.28, 0.08, 0.9, 0.0])
"""A configuration outside the map (planner start), panda_joint4 above the set."""


def _bisect(lo: np.ndarray, hi: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k = np.argmax((hi - lo) * weight, axis=1)
    r = np.arange(len(lo))
    mid = 0.5 * (lo[r, k] + hi[r, k])
    hi1, lo2 = hi.copy(), lo.copy()
    hi1[r, k] = mid
    lo2[r, k] = mid
    return np.concatenate([lo, lo2]), np.concatenate([hi1, hi])


def build_seven_map(tol: float = 0.008):
    """``(robot, smap)``: spatial7 and its sampled map of rank J* < 6 (``singularity="rank"``), robot spec embedded."""
    from smap_core import load_robot
    from smap_core.maps.measure import measure_and_gradient
    from smap_core.maps.robot_spec import capture_robot_spec
    from smap_core.maps.smap import SMap

    robot = load_robot("spatial7")
    rng = np.random.default_rng(0)
    _, grad = measure_and_gradient(robot, rng.uniform(REGION_LOWER, REGION_UPPER, (2000, 7)))
    bound = 2.0 * np.abs(grad).max(axis=0)
    bound[6] = 0.0  # held
    lo, hi = REGION_LOWER[None].copy(), REGION_UPPER[None].copy()
    kept_lo, kept_hi = [], []
    while len(lo):
        slack = (0.5 * (hi - lo)) @ bound
        maybe = robot.sigma_min(0.5 * (lo + hi)) <= slack
        lo, hi, slack = lo[maybe], hi[maybe], slack[maybe]
        small = slack <= tol
        kept_lo.append(lo[small])
        kept_hi.append(hi[small])
        lo, hi = _bisect(lo[~small], hi[~small], bound)
    lower, upper = np.concatenate(kept_lo), np.concatenate(kept_hi)
    smap = SMap(lower, upper, np.ones(len(lower), dtype=np.int8), joints=robot.joint_names,
                search_lower=REGION_LOWER, search_upper=REGION_UPPER, searched=[True] * 6 + [False],
                robot="spatial7", robot_digest=robot.digest, criterion="sampled", epsilon=tol,
                singularity="rank", robot_spec=capture_robot_spec(robot))
    return robot, smap
