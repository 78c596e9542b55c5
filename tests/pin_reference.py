"""An independent reference: the same robot built with pinocchio (crba + frame Jacobian).

Only the spec's *data* is shared with smap_core (masses, URDF, mount, locked joints);
the dynamics are pinocchio's own: ``J* = J_m - J_b M_b^-1 M_bm`` from the free-flyer
mass matrix and the end-effector frame Jacobian (LOCAL_WORLD_ALIGNED, base at identity),
expressed in the spacecraft frame S (the mount's rotation taken from pinocchio's own rpy
convention, so a mistake in how smap applies ``mount_rpy`` shows).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from smap_core.robot.model import PLANAR_XZ_INDICES, load_spec, resolve_urdf


class PinocchioRobot:
    def __init__(self, name: str):
        spec, path, _ = load_spec(name)
        base, arm = spec["base"], spec["arm"]
        full = pin.buildModelFromUrdf(str(resolve_urdf(arm["urdf"], path.parent)), pin.JointModelFreeFlyer())
        # The root link rides on the free-flyer; the spacecraft frame S (its CoM) sits at
        # the mount's pose from it, rotated by pinocchio's own rpy convention.
        root = full.frames[full.getFrameId(arm["root_link"])]
        assert root.parentJoint == 1
        T_S_root = pin.SE3(pin.rpy.rpyToMatrix(*base.get("mount_rpy", [0.0, 0.0, 0.0])), np.array(base["mount_xyz"], float))
        T_J_S = root.placement * T_S_root.inverse()  # S in the free-flyer joint's frame
        ixx, iyy, izz, ixy, ixz, iyz = (base.get("scale", 1.0) * v for v in base["inertia"])
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        mass = base["mass"] * base.get("scale", 1.0)
        full.inertias[1] = full.inertias[1] + T_J_S.act(pin.Inertia(mass, np.zeros(3), inertia))
        R = T_J_S.inverse().rotation  # joint-frame axes (pinocchio's world at the neutral base) -> S
        self.R6 = np.block([[R, np.zeros((3, 3))], [np.zeros((3, 3)), R]])
        locked = arm.get("locked", {})
        q_ref = pin.neutral(full)
        lock_ids = []
        for joint_name, value in locked.items():
            jid = full.getJointId(joint_name)
            lock_ids.append(jid)
            q_ref[full.joints[jid].idx_q] = value
        model = pin.buildReducedModel(full, lock_ids, q_ref)
        for pm in arm.get("point_masses", []):
            frame = model.frames[model.getFrameId(pm["link"])]
            lever = frame.placement.act(np.array(pm.get("xyz", [0, 0, 0]), float))
            model.inertias[frame.parentJoint] = model.inertias[frame.parentJoint] + pin.Inertia(pm["mass"], lever, np.zeros((3, 3)))
        self.model, self.data = model, model.createData()
        self.ee = model.getFrameId(arm["end_effector"])
        self.q_idx = [model.joints[model.getJointId(j)].idx_q for j in arm["free_joints"]]
        self.v_idx = [model.joints[model.getJointId(j)].idx_v for j in arm["free_joints"]]
        self.planar = base.get("motion", "spatial") == "planar-xz"

    def generalized_jacobian(self, q: np.ndarray) -> np.ndarray:
        qf = pin.neutral(self.model)
        qf[self.q_idx] = q
        M = pin.crba(self.model, self.data, qf)
        M = np.triu(M) + np.triu(M, 1).T
        J = pin.computeFrameJacobian(self.model, self.data, qf, self.ee, pin.LOCAL_WORLD_ALIGNED)
        b = list(range(6))
        J_star = self.R6 @ (J[:, self.v_idx] - J[:, b] @ np.linalg.solve(M[np.ix_(b, b)], M[np.ix_(b, self.v_idx)]))
        if not self.planar:
            return J_star
        # Planar base: the spacecraft moves in S's x-z plane only; rows and base axes in S.
        P = list(PLANAR_XZ_INDICES)
        Jb_S = self.R6 @ J[:, b] @ self.R6.T
        Mb_S = self.R6 @ M[np.ix_(b, b)] @ self.R6.T
        Mbm_S = self.R6 @ M[np.ix_(b, self.v_idx)]
        Jm_S = self.R6 @ J[:, self.v_idx]
        return Jm_S[P] - Jb_S[np.ix_(P, P)] @ np.linalg.solve(Mb_S[np.ix_(P, P)], Mbm_S[P])

    def det_generalized_jacobian(self, q: np.ndarray) -> float:
        return float(np.linalg.det(self.generalized_jacobian(q)))
