"""An independent reference: the same robot built with pinocchio (crba + frame Jacobian).

Only the spec's *data* is shared with smap_core (masses, URDF, mount, locked joints);
the dynamics are pinocchio's own: ``J* = J_m - J_b M_b^-1 M_bm`` from the free-flyer
mass matrix and the end-effector frame Jacobian (LOCAL_WORLD_ALIGNED, base at identity).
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
        # The free-flyer's body is panda_link0; the spacecraft CoM sits at -r0 from it.
        ixx, iyy, izz, ixy, ixz, iyz = (base.get("scale", 1.0) * v for v in base["inertia"])
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        mass = base["mass"] * base.get("scale", 1.0)
        full.inertias[1] = full.inertias[1] + pin.Inertia(mass, -np.array(base["mount_xyz"], float), inertia)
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
        base = list(PLANAR_XZ_INDICES) if self.planar else list(range(6))
        rows = base
        M_b, M_bm = M[np.ix_(base, base)], M[np.ix_(base, self.v_idx)]
        J_b, J_m = J[np.ix_(rows, base)], J[np.ix_(rows, self.v_idx)]
        return J_m - J_b @ np.linalg.solve(M_b, M_bm)

    def det_generalized_jacobian(self, q: np.ndarray) -> float:
        return float(np.linalg.det(self.generalized_jacobian(q)))
