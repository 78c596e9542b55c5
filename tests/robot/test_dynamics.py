"""Float kinematics and dynamics against pinocchio (an independent implementation)."""

from __future__ import annotations

import numpy as np
import pytest
from pin_reference import PinocchioRobot

import smap_core
from smap_core import SmapError

PRESETS = ["spatial6", "planar3"]


def _configs(robot, count, seed):
    return np.random.default_rng(seed).uniform(robot.lower, robot.upper, (count, robot.n))


@pytest.fixture(scope="module", params=PRESETS)
def pair(request):
    return smap_core.load_robot(request.param), PinocchioRobot(request.param)


def _rel(a, b):
    return np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b)))


def test_generalized_jacobian_matches_pinocchio(pair):
    robot, ref = pair
    q = _configs(robot, 1000, 0)
    expected = np.array([ref.generalized_jacobian(x) for x in q])
    for method in ("eq8", "eq11", "generic"):
        J = robot.generalized_jacobian(q, method=method)
        assert J.shape == (1000, robot.task_dim, robot.n)
        assert _rel(J, expected) < 1e-9, method
    det = robot.det_generalized_jacobian(q)
    det_ref = np.linalg.det(expected)
    assert np.max(np.abs(det - det_ref) / np.maximum(np.abs(det_ref), 1e-12)) < 1e-7


def test_batch_shapes(pair):
    robot, _ = pair
    q = _configs(robot, 6, 1).reshape(3, 1, 2, robot.n)
    det = robot.det_generalized_jacobian(q)
    assert det.shape == (3, 1, 2)
    flat = robot.det_generalized_jacobian(q.reshape(-1, robot.n))
    np.testing.assert_allclose(det.reshape(-1), flat)
    assert robot.det_generalized_jacobian(q[0, 0, 0]).shape == ()


def test_det_sign_does_not_depend_on_last_joint(pair):
    """The paper's property (Section II-B): singularities do not depend on the last joint."""
    robot, ref = pair
    rng = np.random.default_rng(2)
    q = _configs(robot, 200, 3)
    sweep = np.linspace(robot.lower[-1], robot.upper[-1], 41)
    qs = np.repeat(q[:, None, :], sweep.size, axis=1)
    qs[..., -1] = sweep
    det = robot.det_generalized_jacobian(qs)
    # Configurations close to the singular set can flip from rounding alone; keep clear ones.
    clear = np.min(np.abs(det), axis=1) > 1e-9
    assert clear.sum() > 150
    assert np.all(np.sign(det[clear]) == np.sign(det[clear, :1]))
    # And with pinocchio on a few of them, independently.
    for row in q[rng.choice(len(q), 5, replace=False)]:
        dets = []
        for v in sweep[::8]:
            row2 = row.copy()
            row2[-1] = v
            dets.append(ref.det_generalized_jacobian(row2))
        assert len(set(np.sign(dets))) == 1


def test_a_matrix_schur_identity(pair):
    """det A = det(M_b) det(J*), and det M_b > 0 (the block matrix A of the criteria pa*)."""
    robot, _ = pair
    q = _configs(robot, 50, 4)
    A = robot.a_matrix(q)
    sm = robot.system_matrices(q)
    det_Mb = np.linalg.det(sm.M_b)
    assert np.all(det_Mb > 0)
    np.testing.assert_allclose(np.linalg.det(A), det_Mb * robot.det_generalized_jacobian(q), rtol=1e-8)


def test_base_twist_conserves_momentum(pair):
    """With nu_b from eq. 6, the momentum about the base, M_b nu_b + M_bm qdot, is zero."""
    robot, _ = pair
    q = _configs(robot, 20, 5)
    qdot = np.random.default_rng(6).normal(size=q.shape)
    nu = robot.base_twist(q, qdot)
    sm = robot.system_matrices(q)
    idx = [0, 2, 4] if robot.task_dim == 3 else list(range(6))
    h = (sm.M_b @ nu[:, idx, None])[..., 0] + (sm.M_bm @ qdot[..., None])[..., 0]
    assert np.max(np.abs(h)) < 1e-9 * np.max(np.abs(sm.M_bm))
    # End-effector twist = J_b nu_b + J_m qdot = J* qdot (eq. 5, 7).
    nu_e = (sm.J_b @ nu[:, idx, None])[..., 0] + (sm.J_m @ qdot[..., None])[..., 0]
    np.testing.assert_allclose(nu_e, (robot.generalized_jacobian(q) @ qdot[..., None])[..., 0], atol=1e-10)


def test_spec_values_reach_the_model():
    robot = smap_core.load_robot("spatial6")
    planar = smap_core.load_robot("planar3")
    assert robot.joint_names == ("panda_joint1", "panda_joint2", "panda_joint4", "panda_joint5", "panda_joint6", "panda_joint7")
    assert planar.joint_names == ("panda_joint2", "panda_joint4", "panda_joint6")
    # 322 kg spacecraft + Panda links (+ hand, fingers) + 3 kg payload; planar at 50 %.
    assert 340 < robot.total_mass < 345
    assert robot.total_mass - planar.total_mass == pytest.approx(161.0)
    assert robot.digest != planar.digest


@pytest.mark.parametrize(
    "bad, match",
    [
        ([0.0] * 5, r"shape \(\.\.\., 6\)"),
        ([0.0, 0.0, np.nan, 0.0, 0.0, 0.0], "NaN"),
        ("abc", "numbers"),
    ],
)
def test_bad_configuration(bad, match):
    robot = smap_core.load_robot("spatial6")
    with pytest.raises(SmapError, match=match):
        robot.det_generalized_jacobian(bad)


def test_bad_specs(tmp_path):
    with pytest.raises(SmapError, match="unknown robot"):
        smap_core.load_robot("no-such-robot")
    spec = (smap_core.robot.model.PRESETS_DIR / "spatial6.toml").read_text()
    cases = {
        "malformed.toml": "[base\nmass = 1",
        "missing_urdf.toml": spec.replace('urdf = "erd:panda_description/urdf/panda.urdf"', 'urdf = "nowhere.urdf"'),
        "unknown_joint.toml": spec.replace('"panda_joint7"]', '"panda_joint9"]'),
        "unlocked.toml": spec.replace("panda_joint3 = 0.0\n", ""),
    }
    matches = {"malformed.toml": "malformed robot spec", "missing_urdf.toml": "URDF file not found", "unknown_joint.toml": "unknown joint 'panda_joint9'", "unlocked.toml": "neither free nor locked"}
    for name, text in cases.items():
        path = tmp_path / name
        path.write_text(text)
        with pytest.raises(SmapError, match=matches[name]):
            smap_core.load_robot(str(path))
    bad_urdf = tmp_path / "bad.urdf"
    bad_urdf.write_text("<robot><link name='a'>")
    path = tmp_path / "bad_urdf.toml"
    path.write_text(spec.replace('urdf = "erd:panda_description/urdf/panda.urdf"', f'urdf = "{bad_urdf}"'))
    with pytest.raises(SmapError, match="malformed URDF"):
        smap_core.load_robot(str(path))


def test_user_robot_loads_like_a_preset(tmp_path):
    """Any URDF arm plus a base spec loads the same way: a 2-link arm written here."""
    urdf = tmp_path / "arm.urdf"
    link = lambda name, m: f"""<link name="{name}"><inertial><origin xyz="0.1 0 0"/><mass value="{m}"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial></link>"""
    joint = lambda name, parent, child, x: f"""<joint name="{name}" type="revolute"><parent link="{parent}"/>
        <child link="{child}"/><origin xyz="{x} 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3"/></joint>"""
    urdf.write_text(f"<robot name='two'>{link('l0', 1)}{link('l1', 2)}{link('l2', 1)}{joint('j1', 'l0', 'l1', 0.2)}{joint('j2', 'l1', 'l2', 0.5)}</robot>")
    spec = tmp_path / "two.toml"
    spec.write_text(
        """[robot]\nname = "two"\n[base]\nmass = 10.0\ninertia = [1, 1, 1, 0, 0, 0]\nmount_xyz = [0.3, 0, 0]\nmotion = "spatial"\n"""
        """[arm]\nurdf = "arm.urdf"\nroot_link = "l0"\nend_effector = "l2"\nfree_joints = ["j1", "j2"]\n"""
    )
    robot = smap_core.load_robot(str(spec))
    assert robot.joint_names == ("j1", "j2") and robot.task_dim == 6
    J = robot.generalized_jacobian([[0.1, 0.4]])
    assert J.shape == (1, 6, 2)
    # The 2-link planar-in-z arm: J* columns have no v_z, w_x, w_y components.
    assert np.allclose(J[0, [2, 3, 4]], 0.0, atol=1e-12)


def _spatial_restricted(model, q):
    """The spatial eq. 3-5 matrices restricted to the planar rows/columns (v_x, v_z, w_y)."""
    from smap_core.robot import dynamics as d

    mt = d.momentum_terms(model, q)
    kin, batch = mt.kin, q.shape[:-1]
    M_b = d._spatial_inertia(mt.mass, mt.first, mt.inertia_O, batch)
    M_bm = np.stack([np.concatenate([P, L], -1) for P, L in zip(mt.P, mt.L)], -1)
    J_m = np.stack([np.concatenate([np.cross(kin.z[j], kin.p_ee - kin.p_joint[j]), kin.z[j]], -1) for j in range(1, model.n + 1)], -1)
    J_b = d._block([[d._eye(batch), -d.skew(kin.p_ee)], [np.zeros(batch + (3, 3)), d._eye(batch)]])
    idx = np.array([0, 2, 4])
    return M_b[..., idx[:, None], idx], M_bm[..., idx, :], J_b[..., idx[:, None], idx], J_m[..., idx, :]


def test_planar_matrices_are_the_restricted_spatial_ones():
    """``planar_system_matrices`` computes only the planar entries: the same values, on
    floats, and enclosures of them on intervals and Taylor models."""
    from smap_core.robot import dynamics
    from smap_core.arith.interval import Interval
    from smap_core.arith.taylor import TMSpace, variables

    robot = smap_core.load_robot("planar3")
    q = _configs(robot, 400, 21)
    new = dynamics.system_matrices(robot.model, q)
    for got, want in zip((new.M_b, new.M_bm, new.J_b, new.J_m), _spatial_restricted(robot.model, q)):
        assert np.max(np.abs(got - want)) <= 1e-13 * max(1.0, np.max(np.abs(want)))
    lo, hi = q - 0.02, q + 0.02
    pts = lo + (hi - lo) * np.random.default_rng(22).uniform(size=(30,) + q.shape)
    values = _spatial_restricted(robot.model, pts)
    boxes = dynamics.system_matrices(robot.model, Interval(lo, hi))
    tms = dynamics.system_matrices(robot.model, variables(TMSpace(3, 2), lo, hi, var_axes=[0, 1, 2]))
    for enclosure in (boxes, tms):
        for encl, v in zip((enclosure.M_b, enclosure.M_bm, enclosure.J_b, enclosure.J_m), values):
            b = encl if isinstance(encl, Interval) else encl.bound()
            assert np.all((v >= b.lo) & (v <= b.hi))


@pytest.mark.parametrize("name", ["spatial6", "spatial7"])
def test_rooted_jacobian_has_pinocchio_determinant_and_singular_values(name):
    """``generalized_jacobian(..., root=k)`` (the twists seen from body ``k``,
    ``dynamics.rooted_kinematics``): its determinant (square J*) and singular values are
    pinocchio's J*'s at every root, and it is pinocchio's J* with both halves rotated by
    that body's orientation."""
    from smap_core.robot import dynamics

    robot, ref = smap_core.load_robot(name), PinocchioRobot(name)
    q = _configs(robot, 200, 4)
    expected = np.array([ref.generalized_jacobian(x) for x in q])
    sv_ref = np.linalg.svd(expected, compute_uv=False)
    R = dynamics.chain_kinematics(robot.model, q).R
    for root in range(robot.model.n + 1):
        J = dynamics.generalized_jacobian(robot.model, q, root=root)
        Rt = np.swapaxes(R[root], -1, -2)
        assert _rel(J, np.concatenate([Rt @ expected[:, :3], Rt @ expected[:, 3:]], axis=1)) < 1e-9, root
        assert _rel(np.linalg.svd(J, compute_uv=False), sv_ref) < 1e-9, root
        if J.shape[-1] == J.shape[-2]:
            det, det_ref = np.linalg.det(J), np.linalg.det(expected)
            assert np.max(np.abs(det - det_ref) / np.maximum(np.abs(det_ref), 1e-12)) < 1e-7, root
    with pytest.raises(ValueError):
        dynamics.rooted_kinematics(robot.model, q, robot.model.n + 1)
