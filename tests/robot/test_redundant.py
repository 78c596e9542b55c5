"""The redundant arm spatial7 (J* is 6x7) against pinocchio, and why its last joint is not searched.

``docs/redundant.md``: with the end effector on the last link, turning the last joint only
turns the rest of the system rigidly about that joint's axis as seen from the end
effector, so ``J*(q, q7) = K J*(q, 0)`` with an invertible ``K``: the null space of ``J*``
in joint space, hence its rank, does not depend on ``q7``, while its singular values do
(the last body's mass is not symmetric about the axis). Both halves are checked here on
pinocchio's ``J*``, independent of smap_core's dynamics.
"""

from __future__ import annotations

import numpy as np
import pytest
from pin_reference import PinocchioRobot
from scipy.optimize import least_squares

import smap_core
from smap_core import SmapError
from smap_core.engine.compute import build_problem
from smap_core.engine.request import MapRequest
from smap_core.engine.scenario import load_scenario
from smap_core.robot.model import PRESETS_DIR


@pytest.fixture(scope="module")
def pair():
    return smap_core.load_robot("spatial7"), PinocchioRobot("spatial7")


def _region(n: int, rng: np.random.Generator, count: int) -> np.ndarray:
    sc = load_scenario("spatial7")
    q = rng.uniform(sc.lower, sc.upper, (count, n))
    return q


def test_spatial7_jacobian_matches_pinocchio(pair):
    robot, ref = pair
    assert (robot.n, robot.task_dim, robot.singularity) == (7, 6, "rank")
    q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (200, robot.n))
    expected = np.array([ref.generalized_jacobian(x) for x in q])
    for method in ("eq8", "eq11", "generic"):
        J = robot.generalized_jacobian(q, method=method)
        assert J.shape == (200, 6, 7)
        assert np.max(np.abs(J - expected)) / np.max(np.abs(expected)) < 1e-9, method
    sv = np.linalg.svd(expected, compute_uv=False)
    assert np.allclose(robot.singular_values(q), sv, rtol=1e-7, atol=1e-12)
    yoshikawa = np.sqrt(np.linalg.det(expected @ np.swapaxes(expected, -1, -2)))
    assert np.allclose(robot.manipulability(q), yoshikawa, rtol=1e-6)
    with pytest.raises(SmapError, match="det J\\* needs a square J\\*"):
        robot.det_generalized_jacobian(q[0])


def test_null_space_of_jstar_does_not_depend_on_the_last_joint(pair):
    """Rows of J*(q, t) lie in the row space of J*(q, 0): the stacked 12x7 matrix has rank 6."""
    _, ref = pair
    rng = np.random.default_rng(1)
    q = _region(7, rng, 20)
    moved = 0
    for x in q:
        J0 = ref.generalized_jacobian(np.append(x[:6], 0.0))
        for t in rng.uniform(-2.8, 2.8, 3):
            Jt = ref.generalized_jacobian(np.append(x[:6], t))
            sv = np.linalg.svd(np.vstack([J0, Jt]), compute_uv=False)
            assert sv[6] < 1e-9 * sv[0], (x, t, sv)
            # not a trivial identity: the singular values of J* do move with t
            s0, st = np.linalg.svd(J0, compute_uv=False), np.linalg.svd(Jt, compute_uv=False)
            moved += np.max(np.abs(st - s0) / s0) > 1e-6
    assert moved > 0.9 * 60


def test_a_wrong_last_joint_would_be_caught(pair):
    """The same stacked test at a change of joint 6 (not the last) fails: the test can fail."""
    _, ref = pair
    x = _region(7, np.random.default_rng(2), 1)[0]
    J0 = ref.generalized_jacobian(x)
    y = x.copy()
    y[5] += 0.5
    sv = np.linalg.svd(np.vstack([J0, ref.generalized_jacobian(y)]), compute_uv=False)
    assert sv[6] > 1e-6 * sv[0]  # 1000x the bound the last joint meets


def test_rank_loss_at_q7_0_holds_at_every_q7(pair):
    """sigma_min of pinocchio's J* driven to ~0 at q7 = 0 stays ~0 at other q7."""
    _, ref = pair
    rng = np.random.default_rng(3)
    sc = load_scenario("spatial7")
    found = 0
    for x0 in _region(7, rng, 4):
        def residual(x):
            J = ref.generalized_jacobian(np.append(x, 0.0))
            u = np.linalg.svd(J)[0][:, -1]  # left singular vector of sigma_min
            return u @ J  # |u^T J| = sigma_min
        res = least_squares(residual, x0[:6], xtol=1e-15, ftol=1e-15, gtol=1e-15)
        x = res.x
        s0 = np.linalg.svd(ref.generalized_jacobian(np.append(x, 0.0)), compute_uv=False)
        if s0[-1] > 1e-12 * s0[0] or np.any(x < sc.lower[:6] - 0.3) or np.any(x > sc.upper[:6] + 0.3):
            continue
        found += 1
        for t in (-2.5, -0.7, 1.1, 2.8):
            st = np.linalg.svd(ref.generalized_jacobian(np.append(x, t)), compute_uv=False)
            assert st[-1] < 1e-10 * st[0], (x, t, st)
            assert st[-2] > 1e-4 * st[0]  # rank exactly 5: the drop is the one found
    assert found >= 2


SPEC = (PRESETS_DIR / "spatial6.toml").read_text()


def test_fewer_free_joints_than_task_coordinates_is_refused(tmp_path):
    old = '"panda_joint6", "panda_joint7"]'
    assert old in SPEC and "panda_joint3 = 0.0" in SPEC
    path = tmp_path / "five.toml"
    path.write_text(SPEC.replace(old, '"panda_joint6"]').replace("panda_joint3 = 0.0", "panda_joint3 = 0.0\npanda_joint7 = 0.0"))
    robot = smap_core.load_robot(str(path))
    assert robot.n == 5
    with pytest.raises(SmapError, match=r"has 5 free joints for a 6-dimensional task: J\* never has full rank"):
        build_problem(robot=str(path), epsilon=0.1, initial_splits=2)


@pytest.mark.parametrize("criterion", ["ia", "tm", "cf", "pa2", "pj2"])
def test_det_criteria_are_refused_on_a_redundant_arm(criterion):
    with pytest.raises(SmapError, match=rf"criterion '{criterion}' tests det J\*, but robot 'spatial7' is redundant \(J\* is 6x7"):
        build_problem("spatial7-small", criterion=criterion)


def test_rank_default_and_square_defaults():
    assert build_problem("spatial7-small")[0].criterion == "pr2r"
    assert build_problem("spatial6-small")[0].criterion == "pj2r"  # the scenario's own
    assert MapRequest(robot="spatial6", epsilon=0.5, initial_splits=1).prepare().problem.criterion == "pc2r"
