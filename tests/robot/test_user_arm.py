"""The worked example of docs/robot-spec.md: a UR5 on a spacecraft with a tilted mount, against pinocchio.

The reference builds the same robot in pinocchio from the spec's data only (URDF, masses,
mount) and takes the mount's rotation from pinocchio's own rpy convention, so a mistake in
how smap applies ``mount_rpy`` (or the point mass, or the base inertia's frame) shows here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import smap_core
from smap_core.engine.compute import build_problem
from smap_core.robot.model import load_spec, resolve_urdf

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"
SPEC = EXAMPLES / "ur5-spacecraft.toml"


class Reference:
    """J* = J_m - J_b M_b^-1 M_bm from pinocchio's free-flyer model, expressed in the spacecraft frame S."""

    def __init__(self, spec_path: Path):
        spec, path, _ = load_spec(str(spec_path))
        base, arm = spec["base"], spec["arm"]
        model = pin.buildModelFromUrdf(str(resolve_urdf(arm["urdf"], path.parent)), pin.JointModelFreeFlyer())
        root = model.frames[model.getFrameId(arm["root_link"])]
        assert root.parentJoint == 1  # the root link rides on the free-flyer
        T_S_root = pin.SE3(pin.rpy.rpyToMatrix(*base.get("mount_rpy", [0.0, 0.0, 0.0])), np.array(base["mount_xyz"], float))
        T_J_S = root.placement * T_S_root.inverse()  # S in the free-flyer joint's frame
        ixx, iyy, izz, ixy, ixz, iyz = base["inertia"]
        I_S = pin.Inertia(base["mass"], np.zeros(3), np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]))
        model.inertias[1] = model.inertias[1] + T_J_S.act(I_S)
        for pm in arm.get("point_masses", []):
            frame = model.frames[model.getFrameId(pm["link"])]
            lever = frame.placement.act(np.array(pm.get("xyz", [0, 0, 0]), float))
            model.inertias[frame.parentJoint] = model.inertias[frame.parentJoint] + pin.Inertia(pm["mass"], lever, np.zeros((3, 3)))
        self.model, self.data = model, model.createData()
        self.ee = model.getFrameId(arm["end_effector"])
        self.q_idx = [model.joints[model.getJointId(j)].idx_q for j in arm["free_joints"]]
        self.v_idx = [model.joints[model.getJointId(j)].idx_v for j in arm["free_joints"]]
        R = T_J_S.inverse().rotation  # joint-frame axes (pinocchio's world at the neutral base) -> S
        self.R6 = np.block([[R, np.zeros((3, 3))], [np.zeros((3, 3)), R]])

    def generalized_jacobian(self, q: np.ndarray) -> np.ndarray:
        qf = pin.neutral(self.model)
        qf[self.q_idx] = q
        M = pin.crba(self.model, self.data, qf)
        M = np.triu(M) + np.triu(M, 1).T
        J = pin.computeFrameJacobian(self.model, self.data, qf, self.ee, pin.LOCAL_WORLD_ALIGNED)
        b = list(range(6))
        J_star = J[:, self.v_idx] - J[:, b] @ np.linalg.solve(M[np.ix_(b, b)], M[np.ix_(b, self.v_idx)])
        return self.R6 @ J_star


@pytest.fixture(scope="module")
def pair():
    return smap_core.load_robot(str(SPEC)), Reference(SPEC)


def test_example_jacobian_matches_pinocchio(pair):
    robot, ref = pair
    q = np.random.default_rng(7).uniform(robot.lower, robot.upper, (300, robot.n))
    expected = np.array([ref.generalized_jacobian(x) for x in q])
    for method in ("eq8", "eq11", "generic"):
        J = robot.generalized_jacobian(q, method=method)
        assert np.max(np.abs(J - expected)) / max(1.0, np.max(np.abs(expected))) < 1e-9, method
    det_ref = np.linalg.det(expected)
    det = robot.det_generalized_jacobian(q)
    assert np.max(np.abs(det - det_ref) / np.maximum(np.abs(det_ref), 1e-12)) < 1e-7


def test_the_mount_rotation_matters(pair, tmp_path):
    """The example's rpy is not a no-op: the same arm mounted with rpy = 0 has another J* (and det J*)."""
    robot, _ = pair
    flat = tmp_path / "flat.toml"
    text = SPEC.read_text()
    assert "mount_rpy = [0.35, -0.6, 0.9]" in text
    flat.write_text(text.replace("mount_rpy = [0.35, -0.6, 0.9]", "mount_rpy = [0.0, 0.0, 0.0]"))
    other = smap_core.load_robot(str(flat))
    q = np.random.default_rng(8).uniform(robot.lower, robot.upper, (20, robot.n))
    det_a, det_b = robot.det_generalized_jacobian(q), other.det_generalized_jacobian(q)
    assert np.max(np.abs(det_a - det_b) / np.abs(det_a)) > 1e-3


def test_example_scenario_resolves_its_robot_beside_it():
    problem, frame = build_problem(str(EXAMPLES / "ur5-spacecraft-small.toml"))
    assert frame["robot"].joint_names[0] == "shoulder_pan_joint"
    assert problem.n_initial == 16 and not problem.searched[0] and not problem.searched[-1]
