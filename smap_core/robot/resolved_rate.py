"""Resolved-rate motion of the end effector through a Jacobian (damped least squares).

* ``pose_twist``: the twist ``(v, w)`` that takes an end-effector pose to a goal pose
  (position error, rotation vector of ``R_goal R^T``), each part limited in length.
* ``resolved_rate_step``: the joint step ``dq = J^T (J J^T + lambda^2 I)^-1 nu`` (damped
  least squares, Nakamura and Hanafusa 1986; Wampler 1986) for ``J = J*`` (eq. 8, the
  free-floating robot: the spacecraft moves as zero momentum dictates, eq. 6) or
  ``J = J_m`` (eq. 5, the arm on a fixed base), on the joints of ``mask``, clipped to
  bounds.  It reports the joint-rate amplification ``||dq|| / ||nu||``, which grows like
  ``1 / sigma_min(J)`` near the singular sheet det J* = 0 until the damping caps it at
  ``1 / (2 lambda)``.

Twists are ``(v, w)`` in the spacecraft frame ``S`` (``docs/conventions.md``): ``v`` the
velocity of the end effector's origin, ``w`` the angular velocity.  A planar robot uses the
rows ``(v_x, v_z, w_y)`` of the twist (``smap_core.robot.model.PLANAR_XZ_INDICES``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from smap_core.robot.model import PLANAR_XZ_INDICES

JacobianKind = Literal["generalized", "fixed"]

_AT_BOUND = 1e-9
"""A joint this close to a bound [rad] counts as on it (else a step would shrink towards zero there)."""


def _rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) of a rotation matrix (axis times angle), stable near 0 and pi."""
    c = np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0)
    angle = float(np.arccos(c))
    axis2s = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # 2 sin(angle) axis
    if angle < 1e-6:  # near identity: the skew part is the rotation vector to first order
        return 0.5 * axis2s
    if np.pi - angle < 1e-4:  # near pi: sin vanishes, take the axis from R + I
        B = 0.5 * (R + np.eye(3))
        k = int(np.argmax(np.diag(B)))
        axis = B[:, k] / np.sqrt(max(B[k, k], 1e-300))
        if axis @ axis2s < 0:
            axis = -axis
        return angle * axis / np.linalg.norm(axis)
    return angle * axis2s / (2.0 * np.sin(angle))


def pose_twist(p: Any, R: Any, p_goal: Any, R_goal: Any, *, max_linear: float = np.inf,
               max_angular: float = np.inf) -> np.ndarray:
    """The twist ``(v, w)`` (6,) from pose ``(p (3,), R (3, 3))`` to ``(p_goal, R_goal)``, same frame.

    ``v = p_goal - p`` scaled down to length ``max_linear`` [m] if longer; ``w`` the rotation
    vector of ``R_goal R^T`` (so ``exp(w) R = R_goal``), scaled down to ``max_angular`` [rad].
    Applied for unit time, the unlimited twist moves the pose onto the goal to first order.
    """
    p, p_goal = np.asarray(p, dtype=float), np.asarray(p_goal, dtype=float)
    R, R_goal = np.asarray(R, dtype=float), np.asarray(R_goal, dtype=float)
    if p.shape != (3,) or p_goal.shape != (3,) or R.shape != (3, 3) or R_goal.shape != (3, 3):
        raise ValueError(f"pose_twist expects positions of shape (3,) and rotations (3, 3); got {p.shape}, "
                         f"{R.shape}, {p_goal.shape}, {R_goal.shape}")
    v = p_goal - p
    w = _rotvec(R_goal @ R.T)
    for part, limit in ((v, max_linear), (w, max_angular)):
        norm = float(np.linalg.norm(part))
        if norm > limit:
            part *= limit / norm
    return np.concatenate([v, w])


@dataclass(frozen=True)
class RateStep:
    """One resolved-rate step (``resolved_rate_step``)."""

    dq: np.ndarray
    """Joint step (n,) [rad], clipped to the bounds; zero on joints outside the mask."""
    dq_unclipped: np.ndarray
    """The damped-least-squares step (n,) on all the masked joints, bounds aside."""
    amplification: float
    """``||dq_unclipped|| / ||nu||`` (rad per unit of twist, m and rad mixed); 0 for nu = 0."""
    det: float
    """det of the square Jacobian used (``J*`` or ``J_m``); nan when it is not square."""
    sigma_min: float
    """Smallest singular value of the Jacobian on the masked joints."""
    jacobian: np.ndarray
    """The Jacobian used (m, n), m = 6 (spatial) or 3 (planar), in ``S``."""
    residual: np.ndarray
    """``nu - J dq_unclipped`` (m,): what the damped step leaves of the requested twist."""
    clipped: bool
    """Whether a bound cut the step."""


def task_rows(robot: Any, nu: np.ndarray) -> np.ndarray:
    """The rows of a 6-twist ``(v, w)`` that ``robot``'s Jacobian has (all, or planar ``(v_x, v_z, w_y)``)."""
    nu = np.asarray(nu, dtype=float)
    return nu[list(PLANAR_XZ_INDICES)] if robot.task_dim == 3 else nu


def jacobian(robot: Any, q: np.ndarray, kind: JacobianKind = "generalized") -> np.ndarray:
    """``J*`` (eq. 8, ``"generalized"``) or ``J_m`` (eq. 5, ``"fixed"``) at one configuration. Shape: (m, n)."""
    if kind == "generalized":
        return np.asarray(robot.generalized_jacobian(q), dtype=float)
    if kind == "fixed":
        return np.asarray(robot.system_matrices(np.asarray(q, dtype=float)).J_m, dtype=float)
    raise ValueError(f"jacobian kind must be 'generalized' or 'fixed', got {kind!r}")


def resolved_rate_step(robot: Any, q: Any, nu: Any, damping: float = 0.05, *, kind: JacobianKind = "generalized",
                       mask: Any = None, lower: Any = None, upper: Any = None) -> RateStep:
    """The damped-least-squares joint step that moves the end effector by the twist ``nu``.

    ``dq = J^T (J J^T + damping^2 I)^-1 nu`` with ``J`` the Jacobian of ``kind`` at ``q`` (n,)
    restricted to the joints of ``mask`` (bool (n,), default all); ``nu`` is ``(v, w)`` (6,)
    in ``S`` (a planar robot uses its rows ``(v_x, v_z, w_y)``; a 3-vector is taken as those
    rows).  With ``damping = 0`` and ``J`` of full row rank this is the minimum-norm exact
    solution of ``J dq = nu``, so the end effector moves by ``nu + O(|nu|^2)``.  Bounds
    ``[lower, upper]`` (default the joint limits): a joint at a bound that the step would push
    beyond it is removed from the solve (the others take over its share), then the whole step
    is scaled to stop at the first bound it reaches, so it stays a descent direction for the
    error.  ``amplification`` and ``residual`` describe the step bounds aside (``dq_unclipped``):
    properties of the Jacobian at ``q``, not of where the bounds stop the arm.
    ValueError on bad shapes.
    """
    q = robot.check_q(q)
    n = robot.n
    if q.shape != (n,):
        raise ValueError(f"q must have shape ({n},), got {q.shape}")
    nu = np.asarray(nu, dtype=float)
    m = robot.task_dim
    if nu.shape == (6,):
        nu = task_rows(robot, nu)
    if nu.shape != (m,):
        raise ValueError(f"nu must have shape (6,) or ({m},), got {nu.shape}")
    if not np.isfinite(damping) or damping < 0:
        raise ValueError(f"damping must be >= 0, got {damping}")
    move = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if move.shape != (n,):
        raise ValueError(f"mask must have shape ({n},), got {move.shape}")
    lo = robot.lower if lower is None else np.asarray(lower, dtype=float)
    hi = robot.upper if upper is None else np.asarray(upper, dtype=float)
    J = jacobian(robot, q, kind)
    free = _dls(J, move, nu, damping)  # what the Jacobian asks for, bounds aside
    active = move.copy()
    for _ in range(n + 1):  # a joint at a bound that the step would push further is dropped, then re-solve
        dq = _dls(J, active, nu, damping)
        blocked = active & (((q >= hi - _AT_BOUND) & (dq > 0)) | ((q <= lo + _AT_BOUND) & (dq < 0)))
        if not blocked.any():
            break
        active &= ~blocked
    with np.errstate(divide="ignore", invalid="ignore"):  # scale the whole step to stop at the first bound
        room = np.where(dq > 0, (hi - q) / dq, np.where(dq < 0, (lo - q) / dq, np.inf))
    scale = float(min(1.0, np.min(room))) if room.size else 1.0
    step = np.where(active, np.clip(q + max(scale, 0.0) * dq, lo, hi) - q, 0.0)
    nnu = float(np.linalg.norm(nu))
    amp = float(np.linalg.norm(free)) / nnu if nnu > 0 else 0.0
    det = float(np.linalg.det(J)) if J.shape[0] == J.shape[1] else float("nan")
    Jm = J[:, move]
    sv = np.linalg.svd(Jm, compute_uv=False)
    sigma = float(sv[-1]) if Jm.shape[1] >= m else 0.0
    return RateStep(step, free, amp, det, sigma, J, nu - J @ free, bool(scale < 1.0 or np.any(active != move)))


def _dls(J: np.ndarray, active: np.ndarray, nu: np.ndarray, damping: float) -> np.ndarray:
    """``J_a^T (J_a J_a^T + damping^2 I)^-1 nu`` on the columns ``active``, zero elsewhere. Shape: (n,)."""
    dq = np.zeros(J.shape[1])
    Ja = J[:, active]
    if Ja.shape[1] == 0:
        return dq
    A = Ja @ Ja.T + damping ** 2 * np.eye(J.shape[0])
    try:
        dq[active] = Ja.T @ np.linalg.solve(A, nu)
    except np.linalg.LinAlgError:  # exactly singular and undamped: the least-squares solution
        dq[active] = np.linalg.lstsq(Ja, nu, rcond=None)[0]
    return dq
