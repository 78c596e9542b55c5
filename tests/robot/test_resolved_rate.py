"""Resolved-rate steps through J* and J_m: first-order tracking against finite differences of the kinematics."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import smap_core
from smap_core.robot.resolved_rate import pose_twist, resolved_rate_step


@pytest.fixture(scope="module")
def robot():
    return smap_core.load_robot("spatial6")


def _q(robot, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return robot.lower + (robot.upper - robot.lower) * (0.3 + 0.4 * rng.random(robot.n))


def _moved_twist(robot, q, dq, kind: str) -> np.ndarray:
    """The end effector's actual motion (v, w) in S from q to q + dq, by forward kinematics (and eq. 6's base motion)."""
    p0, R0 = robot.end_effector_pose(q)
    p1, R1 = robot.end_effector_pose(q + dq)
    if kind == "generalized":  # the spacecraft moves by the base twist, midpoint rule (second-order accurate)
        nu_b = robot.base_twist(q + 0.5 * dq, dq)
        Rb = Rotation.from_rotvec(nu_b[3:]).as_matrix()
        p1, R1 = nu_b[:3] + Rb @ p1, Rb @ R1
    w = Rotation.from_matrix(R1 @ R0.T).as_rotvec()
    return np.concatenate([p1 - p0, w])


@pytest.mark.parametrize("kind", ["generalized", "fixed"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_undamped_step_reduces_the_error_to_first_order(robot, kind, seed) -> None:
    q = _q(robot, seed)
    direction = np.random.default_rng(10 + seed).normal(size=6)
    direction /= np.linalg.norm(direction)
    errors = []
    for s in (2e-3, 1e-3, 5e-4):
        nu = s * direction
        step = resolved_rate_step(robot, q, nu, 0.0, kind=kind, lower=np.full(robot.n, -10.0),
                                  upper=np.full(robot.n, 10.0))
        moved = _moved_twist(robot, q, step.dq, kind)
        errors.append(np.linalg.norm(moved - nu))
        assert np.linalg.norm(moved - nu) < 0.05 * s  # the error left is far below the step
    # second-order remainder: halving the twist quarters the error (ratio near 4, not 2)
    assert errors[0] / errors[1] > 3.0 and errors[1] / errors[2] > 3.0


def test_generalized_and_fixed_steps_differ(robot) -> None:
    q = _q(robot, 3)
    nu = np.array([0.01, -0.005, 0.002, 0.0, 0.01, 0.0])
    a = resolved_rate_step(robot, q, nu, 0.0, kind="generalized", lower=q - 1, upper=q + 1)
    b = resolved_rate_step(robot, q, nu, 0.0, kind="fixed", lower=q - 1, upper=q + 1)
    assert not np.allclose(a.dq, b.dq)
    assert np.isclose(a.det, float(robot.det_generalized_jacobian(q)), rtol=1e-8)
    assert np.allclose(a.jacobian @ a.dq, nu, atol=1e-12) and np.allclose(b.jacobian @ b.dq, nu, atol=1e-12)


def test_damping_caps_the_amplification_near_the_singular_sheet(robot) -> None:
    # walk along a ray until det J* changes sign: the amplification grows like 1 / sigma_min there
    q0 = _q(robot, 4)
    ray = np.zeros(robot.n)
    ray[2] = 1.0
    ts = np.linspace(-1.5, 1.5, 3001)
    qs = np.clip(q0 + ts[:, None] * ray, robot.lower, robot.upper)
    det = robot.det_generalized_jacobian(qs)
    k = int(np.flatnonzero(np.sign(det[1:]) != np.sign(det[:-1]))[0])
    q_sing = qs[k]
    U, S, Vt = np.linalg.svd(robot.generalized_jacobian(q_sing))
    nu = 1e-3 * U[:, -1]  # the direction the arm can barely move in
    wide = dict(lower=np.full(robot.n, -10.0), upper=np.full(robot.n, 10.0))
    far = resolved_rate_step(robot, q0, nu, 1e-4, **wide)
    undamped = resolved_rate_step(robot, q_sing, nu, 1e-4, **wide)
    near = resolved_rate_step(robot, q_sing, nu, 0.05, **wide)
    assert S[-1] < 0.05 * S[0]
    assert undamped.amplification > 5 * far.amplification  # grows like 1 / sigma_min near the sheet
    assert near.amplification <= 1.0 / (2 * 0.05) + 1e-9  # DLS bound: sigma / (sigma^2 + lambda^2) <= 1 / (2 lambda)
    assert np.linalg.norm(near.residual) > 0.5 * np.linalg.norm(nu)  # the arm lags: most of nu is left


def test_mask_bounds_and_bad_input(robot) -> None:
    q = _q(robot, 5)
    nu = np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
    mask = np.array([True, True, True, False, True, True])
    step = resolved_rate_step(robot, q, nu, 0.01, mask=mask)
    assert step.dq[3] == 0.0
    tight = resolved_rate_step(robot, q, nu, 0.01, lower=q - 1e-4, upper=q + 1e-4)
    assert tight.clipped and np.all(np.abs(tight.dq) <= 1e-4 + 1e-15)
    # a joint on its bound that the step would push out is dropped; the others still move the end effector towards nu
    free = resolved_rate_step(robot, q, nu, 0.01, lower=q - 1, upper=q + 1)
    j = int(np.argmax(free.dq))
    upper = q + 1
    upper[j] = q[j]
    held = resolved_rate_step(robot, q, nu, 0.01, lower=q - 1, upper=upper)
    assert held.clipped and held.dq[j] == 0.0 and np.any(held.dq != 0)
    naive = free.dq.copy()
    naive[j] = 0.0  # plain clipping of the free step
    assert (held.jacobian @ held.dq) @ nu > 0
    assert np.linalg.norm(nu - held.jacobian @ held.dq) < np.linalg.norm(nu - free.jacobian @ naive)
    with pytest.raises(ValueError, match=r"nu must have shape"):
        resolved_rate_step(robot, q, np.zeros(5))
    with pytest.raises(ValueError, match=r"damping must be >= 0"):
        resolved_rate_step(robot, q, nu, -1.0)
    with pytest.raises(ValueError, match=r"mask must have shape"):
        resolved_rate_step(robot, q, nu, mask=np.ones(3, bool))


def test_pose_twist_limits_and_reaches_the_goal() -> None:
    rng = np.random.default_rng(0)
    R0 = Rotation.random(random_state=1).as_matrix()
    for angle in (1e-8, 0.3, 2.0, np.pi - 1e-6):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        Rg = Rotation.from_rotvec(angle * axis).as_matrix() @ R0
        nu = pose_twist(np.zeros(3), R0, np.array([0.3, 0.0, 0.4]), Rg)
        assert np.allclose(nu[:3], [0.3, 0.0, 0.4])
        assert np.allclose(Rotation.from_rotvec(nu[3:]).as_matrix() @ R0, Rg, atol=1e-6)
    nu = pose_twist(np.zeros(3), R0, np.array([0.3, 0.0, 0.4]), Rg, max_linear=0.05, max_angular=0.1)
    assert np.isclose(np.linalg.norm(nu[:3]), 0.05) and np.isclose(np.linalg.norm(nu[3:]), 0.1)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        pose_twist(np.zeros(2), R0, np.zeros(3), R0)
