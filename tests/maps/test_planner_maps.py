"""The planner on certified maps (planar3 region and the small spatial scenario).

Every accepted step must end outside the map with d_s >= Delta, its segment must miss
every box (exact test), and det J* must keep its sign along the step, checked densely
with the float kernel (independently of the map).
"""

from __future__ import annotations

import numpy as np
import pytest

import smap_core
from smap_core.maps.planner import plan, plan_manipulability


def _starts(smap, robot, count, seed, delta):
    rng = np.random.default_rng(seed)
    lo, hi = np.maximum(smap.search_lower, robot.lower), np.minimum(smap.search_upper, robot.upper)
    q = rng.uniform(lo, hi, (4000, len(lo)))
    if not smap.searched[-1]:
        q[:, -1] = 0.0
    clear = q[smap.distance(q) > delta + 0.005]
    assert len(clear) >= count, f"only {len(clear)} starts clear of the map"
    return list(clear[:count])


def _check_run(res, smap, robot, delta):
    it = res.iterates
    assert len(it) >= 1
    d = smap.distance(it)
    assert np.all(d >= delta - 1e-9), d
    if len(it) > 1:
        assert not np.any(smap.segment_intersects(it[:-1], it[1:]))
        t = np.linspace(0.0, 1.0, 64)
        dense = it[:-1, None, :] + t[None, :, None] * (it[1:] - it[:-1])[:, None, :]
        det = robot.det_generalized_jacobian(dense)
        assert np.all(np.sign(det) == np.sign(det[:, :1])), "det J* changes sign along an accepted step"


@pytest.mark.parametrize("which", ["coarse_planar_map", "small_spatial_map"])
def test_planner_steps_stay_clear_of_the_map(which, request):
    smap = request.getfixturevalue(which)
    robot = smap_core.load_robot(smap.robot)
    delta = 0.03
    runs = 0
    for q0, cost in zip(_starts(smap, robot, 3, seed=0, delta=delta), ("joint:1", "joint:2", "joint:3")):
        res = plan(smap, robot, q0, cost=cost, delta=delta, beta_star=0.15, beta_min=0.001, beta_max=0.25)
        _check_run(res, smap, robot, delta)
        runs += 1
    assert runs == 3


def test_manipulability_baseline_may_cross_where_the_map_planner_does_not(coarse_planar_map):
    """Fig. 4's point: the local manipulability constraint can step across det J* = 0."""
    smap = coarse_planar_map
    robot = smap_core.load_robot(smap.robot)
    crossed = 0
    for q0 in _starts(smap, robot, 6, seed=4, delta=0.05):
        base = plan_manipulability(robot, q0, cost="joint:2", threshold=1e-4, beta_min=0.001, beta_max=0.25)
        dets = robot.det_generalized_jacobian(base.iterates)
        crossed += int(np.any(np.sign(dets) != np.sign(dets[0])))
        res = plan(smap, robot, q0, cost="joint:2", delta=0.03)
        _check_run(res, smap, robot, 0.03)
    assert crossed >= 1
