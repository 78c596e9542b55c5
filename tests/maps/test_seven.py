"""Maps of rank J* < 6 for the redundant spatial7 robot (7 joints, J* 6x7): the measure and
its gradient, the planner and its baseline, keep-clear, the figures.

The map is the sampled one of ``tests/seven_map.py`` (not certified).  Independent
references: pinocchio's J* (``pin_reference``) for sigma_min and the manipulability,
central finite differences for the gradients, ``det_and_gradient`` for a square J*, and
Nelder-Mead minima of sigma_min for where the map must have boxes.
"""

from __future__ import annotations

import numpy as np
import pytest
from pin_reference import PinocchioRobot
from scipy.optimize import minimize
from seven_map import REGION_LOWER, REGION_UPPER, START

from smap_core import load_robot
from smap_core.errors import SmapError
from smap_core.maps import figures
from smap_core.maps.keep_clear import keep_clear_step
from smap_core.maps.measure import (crossings, manipulability_and_gradient, measure, measure_and_gradient,
                                    min_sigma_along)
from smap_core.maps.planner import det_sign_changes, plan, plan_manipulability
from smap_core.robot.det_gradient import det_and_gradient


@pytest.fixture(scope="module")
def configurations():
    robot = load_robot("spatial7")
    rng = np.random.default_rng(3)
    lo, hi = np.maximum(robot.lower, -2.0), np.minimum(robot.upper, 2.0)
    return robot, rng.uniform(lo, hi, (40, 7))


def test_sigma_min_and_manipulability_match_pinocchio(configurations) -> None:
    robot, q = configurations
    ref = PinocchioRobot("spatial7")
    sv = np.array([np.linalg.svd(ref.generalized_jacobian(x), compute_uv=False) for x in q])
    assert sv.shape == (40, 6)
    np.testing.assert_allclose(measure(robot, q), sv[:, -1], rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(robot.manipulability(q), np.prod(sv, axis=1), rtol=1e-9, atol=1e-15)
    # Yoshikawa's sqrt(det(J J^T)) from pinocchio's J* directly
    dets = np.array([np.linalg.det(J @ J.T) for J in (ref.generalized_jacobian(x) for x in q)])
    np.testing.assert_allclose(robot.manipulability(q), np.sqrt(dets), rtol=1e-7)


@pytest.mark.parametrize("which", ["sigma_min", "manipulability"])
def test_gradients_match_finite_differences(configurations, which: str) -> None:
    robot, q = configurations
    fn, f = ((measure_and_gradient, robot.sigma_min) if which == "sigma_min"
             else (manipulability_and_gradient, robot.manipulability))
    value, grad = fn(robot, q)
    np.testing.assert_allclose(value, f(q), rtol=1e-12, atol=1e-16)
    h = 1e-6
    fd = np.stack([(f(q + h * e) - f(q - h * e)) / (2 * h) for e in np.eye(7)], axis=-1)
    assert grad.shape == (40, 7)
    np.testing.assert_allclose(grad, fd, atol=1e-8 * max(1.0, float(np.abs(fd).max())))
    assert np.abs(grad).max() > 1e-3  # not trivially zero


def test_square_jacobian_agrees_with_det_gradient() -> None:
    robot = load_robot("spatial6")
    q = np.random.default_rng(0).uniform(-1.0, 1.0, (20, 6))
    det, gdet = det_and_gradient(robot.model, q)
    value, grad = measure_and_gradient(robot, q)
    np.testing.assert_array_equal(value, det)
    np.testing.assert_array_equal(grad, gdet)
    m, gm = manipulability_and_gradient(robot, q)
    np.testing.assert_allclose(m, np.abs(det), rtol=1e-10)
    np.testing.assert_allclose(gm, np.sign(det)[:, None] * gdet, rtol=1e-7, atol=1e-14)


def test_measure_rejects_bad_shapes(configurations) -> None:
    robot, q = configurations
    with pytest.raises(SmapError, match="shape"):
        measure_and_gradient(robot, q[0])
    with pytest.raises(SmapError, match=r"\(\.\.\., 7\)"):
        manipulability_and_gradient(robot, q[:, :6])


def test_the_map_encloses_the_rank_deficient_configurations_found(seven_map) -> None:
    robot, smap = seven_map
    assert smap.singularity == "rank" and smap.n == 7 and list(smap.searched) == [True] * 6 + [False]
    rng = np.random.default_rng(1)
    lo, hi = REGION_LOWER[:6], REGION_UPPER[:6]
    found = 0
    for x0 in rng.uniform(lo, hi, (4, 6)):
        res = minimize(lambda x: float(robot.sigma_min(np.r_[np.clip(x, lo, hi), 0.0])), x0, method="Nelder-Mead",
                       options={"xatol": 1e-9, "fatol": 1e-13, "maxfev": 4000})
        q = np.r_[np.clip(res.x, lo, hi), 0.0]
        if float(robot.sigma_min(q)) < 1e-8:  # rank J* < 6 to float precision
            found += 1
            assert bool(smap.contains(q)), f"rank-deficient q = {q} lies outside every box"
    assert found >= 2


def test_plan_on_a_rank_map(seven_map) -> None:
    robot, smap = seven_map
    res = plan(smap, robot, START, cost="joint:4")
    assert res.nit >= 1 and res.x[3] < START[3]
    it = res.iterates
    assert np.all(np.isnan(res.dets))  # a 6x7 J* has no det
    np.testing.assert_allclose(res.sigma_mins, robot.sigma_min(it), rtol=1e-12)
    assert np.all(smap.clearance(it[1:]) >= 0.03 - 1e-12)
    assert not np.any(smap.segment_intersects(it[:-1], it[1:]))
    assert np.all(it[:, 6] == 0.0)  # the held joint never moves
    base = plan_manipulability(robot, START, cost="joint:4", smap=smap)
    assert base.extra["threshold"] == pytest.approx(0.05 * float(robot.manipulability(START)))
    assert np.all(robot.manipulability(base.iterates) >= base.extra["threshold"])
    # the baseline's local constraint lets it step through the map, close to rank J* < 6
    cross = crossings(robot, base.iterates, smap=smap)
    assert cross.any() and not crossings(robot, it, smap=smap).any()
    assert min_sigma_along(robot, base.iterates).min() < 0.1 * min_sigma_along(robot, it).min()
    with pytest.raises(SmapError, match="give the map"):
        crossings(robot, base.iterates)
    with pytest.raises(SmapError, match="square"):
        det_sign_changes(robot, base.iterates)


def test_keep_clear_slides_along_a_rank_map(seven_map) -> None:
    robot, smap = seven_map
    q = np.array(START)
    for _ in range(40):  # push panda_joint4 down into the map, 0.01 rad a step
        step = keep_clear_step(smap, q, np.array([0, 0, 0, -0.01, 0, 0, 0.01]), beta_star=0.15, delta=0.01)
        assert step.dq[6] == 0.0  # held
        q = q + step.dq
        assert float(smap.distance(q)) > 0
    assert q[3] > -0.34  # held off the boxes (they start at panda_joint4 ~ -0.334)


def test_figures_of_a_rank_map(seven_map, tmp_path) -> None:
    robot, smap = seven_map
    fig = figures.projection_figure(smap, 3, 4)
    assert "rank J* < 6" in fig.axes[0].get_title() and fig.axes[0].get_xlabel() == "panda_joint4 [rad]"
    fig = figures.slices_figure(smap, 3, 5, [{0: 0.4, 1: -1.0, 2: 0.0, 4: 0.02}])
    assert "rank J* < 6" in fig._suptitle.get_text()
    assert sum(len(c.get_paths()) for c in fig.axes[0].collections) > 0
    res = plan(smap, robot, START, cost="joint:4")
    base = plan_manipulability(robot, START, cost="joint:4", smap=smap)
    cross = crossings(robot, base.iterates, smap=smap)
    fig = figures.plan_figure(smap, res, base, x=3, y=4, crossings=cross)
    assert fig.axes[1].get_ylabel() == "sigma_min J*"
    np.testing.assert_allclose(fig.axes[1].lines[0].get_ydata(), res.sigma_mins)
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert "step through the map (rank J* < 6)" in labels and not any("det J*" in t for t in labels)
    paths = figures.save_figure(fig, [tmp_path / "f4.png"])
    assert (tmp_path / "f4.png").stat().st_size > 1000 and paths
