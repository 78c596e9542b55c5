"""The free-floating spacecraft's pose (no viser here).

``integrate_base``: the spacecraft's pose after the joints move along a straight path, by
integrating the base twist of eq. 6 (zero momentum); ``BasePose`` and its conversions to
and from 4x4 transforms and scipy rotations (quaternions are wxyz, as viser takes them).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass
class BasePose:
    """Pose of the spacecraft frame S in the world: position (3,) m and quaternion wxyz (4,)."""

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    wxyz: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))

    def copy(self) -> BasePose:
        return BasePose(self.position.copy(), self.wxyz.copy())


def rotation_from_wxyz(wxyz: np.ndarray) -> Rotation:
    w, x, y, z = wxyz
    return Rotation.from_quat([x, y, z, w])  # scipy's order is xyzw


def wxyz_from_rotation(rot: Rotation) -> np.ndarray:
    x, y, z, w = rot.as_quat()
    return np.array([w, x, y, z])


def integrate_base(robot: Any, q_from: np.ndarray, q_to: np.ndarray, pose: BasePose, *, max_step: float = 0.01) -> BasePose:
    """Spacecraft pose after the joints move straight from ``q_from`` to ``q_to`` (n,).

    The path is cut into steps of at most ``max_step`` rad (largest joint change); on each
    step the base twist ``(v, w)`` of eq. 6 (in S, zero momentum) is evaluated at the
    step's midpoint for the step's joint change, and composed on the right of the pose:
    ``p += R v``, ``R <- R exp(w)`` (midpoint rule).  All twists are one batched call.
    """
    q_from = np.asarray(q_from, dtype=np.float64)
    q_to = np.asarray(q_to, dtype=np.float64)
    dq = q_to - q_from
    span = float(np.max(np.abs(dq))) if dq.size else 0.0
    if span == 0.0:
        return pose.copy()
    steps = max(1, int(np.ceil(span / max_step)))
    t = (np.arange(steps) + 0.5) / steps
    mids = q_from + t[:, None] * dq
    twists = np.asarray(robot.base_twist(mids, np.broadcast_to(dq / steps, mids.shape)))  # (steps, 6)
    p = pose.position.astype(np.float64).copy()
    rot = rotation_from_wxyz(pose.wxyz)
    for v, w in zip(twists[:, :3], twists[:, 3:]):
        p = p + rot.apply(v)
        rot = rot * Rotation.from_rotvec(w)
    return BasePose(p, wxyz_from_rotation(rot))


def pose_matrix(pose: BasePose) -> np.ndarray:
    """4x4 homogeneous transform of a pose."""
    t = np.eye(4)
    t[:3, :3] = rotation_from_wxyz(pose.wxyz).as_matrix()
    t[:3, 3] = pose.position
    return t


def pose_from_matrix(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), wxyz (4,)) of a 4x4 transform."""
    return np.asarray(t[:3, 3], dtype=np.float64), wxyz_from_rotation(Rotation.from_matrix(t[:3, :3]))
