"""The compiled float J* kernel against the generic numpy code and against pinocchio."""

from __future__ import annotations

import numpy as np
import pytest
from pin_reference import PinocchioRobot

import smap_core
from smap_core import SmapError
from smap_core.robot import dynamics, float_kernels

PRESETS = ["spatial6", "planar3"]


def _configs(robot, count, seed, spread=1.0):
    mid, rad = (robot.lower + robot.upper) / 2, (robot.upper - robot.lower) / 2
    return np.random.default_rng(seed).uniform(mid - spread * rad, mid + spread * rad, (count, robot.n))


@pytest.mark.parametrize("name", PRESETS)
def test_kernel_matches_generic_code(name):
    robot = smap_core.load_robot(name)
    # Beyond the joint limits too: the kernel must not depend on the range.
    q = _configs(robot, 3000, 11, spread=3.0)
    J = float_kernels.generalized_jacobian(robot.model, q)
    J_generic = dynamics.generalized_jacobian(robot.model, q)
    assert J.shape == J_generic.shape == (3000, robot.task_dim, robot.n)
    assert np.max(np.abs(J - J_generic)) < 1e-12 * max(1.0, np.max(np.abs(J_generic)))
    det = float_kernels.det_generalized_jacobian(robot.model, q)
    det_np = np.linalg.det(J_generic)
    assert np.all(np.abs(det - det_np) <= 1e-9 * np.abs(det_np) + 1e-15)


@pytest.mark.parametrize("name", PRESETS)
def test_kernel_matches_pinocchio(name):
    robot, ref = smap_core.load_robot(name), PinocchioRobot(name)
    q = _configs(robot, 500, 12)
    expected = np.array([ref.generalized_jacobian(x) for x in q])
    J = float_kernels.generalized_jacobian(robot.model, q)
    assert np.max(np.abs(J - expected)) < 1e-9 * max(1.0, np.max(np.abs(expected)))
    det_ref = np.array([ref.det_generalized_jacobian(x) for x in q])
    det = float_kernels.det_generalized_jacobian(robot.model, q)
    assert np.all(np.abs(det - det_ref) <= 1e-7 * np.abs(det_ref))
    assert np.mean(np.sign(det) == np.sign(det_ref)) == 1.0


def test_kernel_shapes_and_degenerate_inputs():
    robot = smap_core.load_robot("spatial6")
    q = _configs(robot, 12, 13).reshape(2, 3, 2, robot.n)
    det = float_kernels.det_generalized_jacobian(robot.model, q)
    assert det.shape == (2, 3, 2)
    np.testing.assert_array_equal(det.reshape(-1), float_kernels.det_generalized_jacobian(robot.model, q.reshape(-1, robot.n)))
    assert float_kernels.generalized_jacobian(robot.model, q[0, 0, 0]).shape == (6, 6)
    assert float_kernels.det_generalized_jacobian(robot.model, np.zeros((0, robot.n))).shape == (0,)
    # Fortran-ordered and strided input give the same values as a contiguous copy.
    qf = np.asfortranarray(q.reshape(-1, robot.n))
    np.testing.assert_array_equal(float_kernels.det_generalized_jacobian(robot.model, qf[::2]), det.reshape(-1)[::2])


@pytest.mark.parametrize("name", PRESETS)
def test_a_configuration_gives_the_same_bits_in_any_lane_and_batch(name):
    # The kernel works LANES configurations at a time and reuses the cosine and sine of a
    # coordinate equal to the one before it: neither may change a configuration's bits.
    robot = smap_core.load_robot(name)
    rng = np.random.default_rng(14)
    q = _configs(robot, 150, 15)
    q[10:40] = q[10]  # runs of repeated configurations and coordinates
    q[40:70, 0] = q[39, 0]
    q[70:80, :] = 0.0
    q[75:80, 0] = -0.0  # sin(-0) = -0: equal to +0 as floats, not the same bits
    one = np.array([float_kernels.det_generalized_jacobian(robot.model, x[None])[0] for x in q])
    J_one = np.array([float_kernels.generalized_jacobian(robot.model, x[None])[0] for x in q])
    for size in (1, 7, float_kernels.LANES - 1, float_kernels.LANES, float_kernels.LANES + 1, len(q)):
        det = np.concatenate([float_kernels.det_generalized_jacobian(robot.model, q[i : i + size]) for i in range(0, len(q), size)])
        np.testing.assert_array_equal(det.view(np.int64), one.view(np.int64))
        J = np.concatenate([float_kernels.generalized_jacobian(robot.model, q[i : i + size]) for i in range(0, len(q), size)])
        np.testing.assert_array_equal(J.view(np.int64), J_one.view(np.int64))
    order = rng.permutation(len(q))
    np.testing.assert_array_equal(float_kernels.det_generalized_jacobian(robot.model, q[order]).view(np.int64), one[order].view(np.int64))
    # -0 and +0 have their own sines: a -0 after a +0 is computed, not taken from it.
    J_pos = float_kernels.generalized_jacobian(robot.model, np.zeros((1, robot.n)))
    J_neg = float_kernels.generalized_jacobian(robot.model, -np.zeros((1, robot.n)))
    J_both = float_kernels.generalized_jacobian(robot.model, np.concatenate([np.zeros((1, robot.n)), -np.zeros((1, robot.n))]))
    np.testing.assert_array_equal(J_both.view(np.int64), np.concatenate([J_pos, J_neg]).view(np.int64))


def test_non_square_jacobian_has_no_determinant(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(
        "<robot name='one'><link name='l0'><inertial><mass value='1'/><inertia ixx='0.01' ixy='0' ixz='0' iyy='0.01' iyz='0' izz='0.01'/></inertial></link>"
        "<link name='l1'><inertial><origin xyz='0.2 0 0'/><mass value='1'/><inertia ixx='0.01' ixy='0' ixz='0' iyy='0.01' iyz='0' izz='0.01'/></inertial></link>"
        "<joint name='j1' type='revolute'><parent link='l0'/><child link='l1'/><axis xyz='0 0 1'/><limit lower='-3' upper='3'/></joint></robot>"
    )
    spec = tmp_path / "one.toml"
    spec.write_text(
        '[robot]\nname = "one"\n[base]\nmass = 10.0\ninertia = [1, 1, 1, 0, 0, 0]\nmount_xyz = [0.3, 0, 0]\nmotion = "spatial"\n'
        '[arm]\nurdf = "arm.urdf"\nroot_link = "l0"\nend_effector = "l1"\nfree_joints = ["j1"]\n'
    )
    robot = smap_core.load_robot(str(spec))
    q = np.array([[0.2], [1.1]])
    np.testing.assert_allclose(robot.generalized_jacobian(q), robot.generalized_jacobian(q, method="generic"), atol=1e-14)
    with pytest.raises(SmapError, match="square"):
        robot.det_generalized_jacobian(q)
