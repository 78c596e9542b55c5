"""The float singularity measure of a map's robot: ``det J*`` for a square J*, ``sigma_min(J*)`` for a redundant arm.

A map encloses ``det J* = 0`` (``SMap.singularity == "det"``, J* square) or
``rank J* < 6`` (``"rank"``, a redundant arm: J* is 6x7).  What the planner, the figures,
the CLI and the explorer show beside the map follows that notion:

* ``"det"``: ``det J*`` (signed; the singular sheet is where it changes sign) and the
  paper's manipulability ``|det J*|``;
* ``"rank"``: the smallest singular value ``sigma_min(J*)`` (>= 0, zero exactly where J*
  loses rank) and Yoshikawa's manipulability ``sqrt(det(J* J*^T))`` (the product of the
  singular values).  Neither has a sign: for a 6x7 matrix the rank-deficient set is
  generically of codimension 2, so a path passes *near* it rather than *across* it, and a
  step's float check is whether its segment meets a box of the map
  (``crossings``), not a sign change.

``measure_and_gradient`` and ``manipulability_and_gradient`` give the exact gradients
(forward mode: the system matrices on ``smap_core.arith.dual.Dual`` numbers, eq. 8
composed with its derivative as in ``smap_core.robot.det_gradient``) by the derivative of
a singular value, ``d sigma_i = u_i^T dJ* v_i`` (valid where ``sigma_i`` is simple), so
``d prod sigma = sum_i (prod_{j != i} sigma_j) u_i^T dJ* v_i``, which stays accurate at
and near a rank-deficient J* (no division by a vanishing singular value).  Checked against
central finite differences and, for a square J*, against ``det_and_gradient``
(``tests/maps/test_measure.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from smap_core.arith.dual import Dual
from smap_core.errors import SmapError
from smap_core.robot import dynamics

MEASURE = {"det": "det J*", "rank": "sigma_min J*"}
"""The label of the float measure beside a map of each singularity notion."""

CROSSING = {"det": "step across det J* = 0", "rank": "step through the map (rank J* < 6)"}
"""How a baseline step that meets the singular set is called, per singularity notion."""

MANIPULABILITY = {"det": "|det J*|", "rank": "sqrt(det J* J*^T)"}
"""The name of the manipulability (the baseline's constraint) per singularity notion."""


def singularity_of(robot: Any) -> str:
    """``robot.singularity`` (``"det"`` for robots that predate the attribute)."""
    return str(getattr(robot, "singularity", "det"))


def measure(robot: Any, q: Any) -> np.ndarray:
    """``det J*`` (square J*) or ``sigma_min(J*)`` (redundant arm) at ``q`` (*batch, n). Shape: (*batch,)."""
    if singularity_of(robot) == "det":
        return np.asarray(robot.det_generalized_jacobian(q), dtype=np.float64)
    return np.asarray(robot.sigma_min(q), dtype=np.float64)


def sigma_mins(result: Any) -> np.ndarray:
    """A planner run's ``sigma_min J*`` along its iterates (``PlanResult.sigma_mins``; nan where
    the run has none)."""
    values = np.asarray(getattr(result, "sigma_mins", ()), dtype=np.float64)
    return values if values.shape == (len(result.iterates),) else np.full(len(result.iterates), np.nan)


def run_measure(result: Any, notion: str) -> np.ndarray:
    """A planner run's measure along its iterates: ``det J*`` (``PlanResult.dets``) for a map of
    ``det J* = 0``, ``sigma_min J*`` (:func:`sigma_mins`) for one of ``rank J* < 6``."""
    return np.asarray(result.dets, dtype=np.float64) if notion == "det" else sigma_mins(result)


def jacobian_and_derivative(model: Any, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``J*`` (B, m, n) by eq. 8 and its derivatives ``dJ*/dq_k`` (n, B, m, n), exact (dual numbers).

    ``dJ* = dJ_m - dJ_b X - J_b M_b^-1 (dM_bm - dM_b X)``, ``X = M_b^-1 M_bm``.
    """
    sm = dynamics.system_matrices(model, Dual.variables(q))
    Mb, Mbm, Jb, Jm = sm.M_b, sm.M_bm, sm.J_b, sm.J_m
    X = np.linalg.solve(Mb.val, Mbm.val)
    J = Jm.val - Jb.val @ X
    dX = np.linalg.solve(Mb.val[None], Mbm.tan - Mb.tan @ X[None])
    return J, Jm.tan - Jb.tan @ X[None] - Jb.val[None] @ dX


def _check(robot: Any, q: Any) -> np.ndarray:
    q = robot.check_q(q)
    if q.ndim != 2:
        raise SmapError(f"q must have shape (B, {robot.n}), got {q.shape}")
    return q


def manipulability_and_gradient(robot: Any, q: Any) -> tuple[np.ndarray, np.ndarray]:
    """Manipulability ``prod sigma_i(J*)`` and its exact gradient at ``q`` (B, n). Shapes: (B,), (B, n).

    ``|det J*|`` for a square J*, Yoshikawa's ``sqrt(det(J* J*^T))`` for a redundant arm;
    the gradient is ``sum_i (prod_{j != i} sigma_j) u_i^T (dJ*/dq_k) v_i`` (simple singular values).
    """
    q = _check(robot, q)
    J, dJ = jacobian_and_derivative(robot.model, q)
    U, S, Vt = np.linalg.svd(J, full_matrices=False)
    d = S.shape[-1]
    others = np.stack([np.prod(np.delete(S, i, axis=-1), axis=-1) for i in range(d)], axis=-1)  # (B, d)
    # u_i^T dJ_k v_i for every i and k: (B, k, d)
    du = np.einsum("bri,kbrc,bic->bki", U, dJ, Vt)
    return np.prod(S, axis=-1), np.einsum("bki,bi->bk", du, others)


def measure_and_gradient(robot: Any, q: Any) -> tuple[np.ndarray, np.ndarray]:
    """The measure (``det J*`` or ``sigma_min(J*)``) and its exact gradient at ``q`` (B, n). Shapes: (B,), (B, n).

    For ``"rank"``: ``d sigma_min = u_min^T dJ* v_min``, valid where the smallest singular
    value is simple (at ``sigma_min = 0`` the measure has a kink along the normal of the
    rank-deficient set; the formula gives one of its one-sided derivatives).
    """
    q = _check(robot, q)
    if singularity_of(robot) == "det":
        from smap_core.robot.det_gradient import det_and_gradient

        return det_and_gradient(robot.model, q)
    J, dJ = jacobian_and_derivative(robot.model, q)
    U, S, Vt = np.linalg.svd(J, full_matrices=False)
    return S[:, -1], np.einsum("br,kbrc,bc->bk", U[:, :, -1], dJ, Vt[:, -1, :])


def crossings(robot: Any, path: Any, *, smap: Any = None, samples: int = 64) -> np.ndarray:
    """(k,) bool: which steps of ``path`` (k+1, n) meet the singular set, as a float check.

    ``"det"``: ``det J*`` changes sign or vanishes at ``samples`` points of the step
    (``smap_core.maps.planner.det_sign_changes``), independent of the map.  ``"rank"``:
    sigma_min has no sign, so the step is tested against the map's boxes instead (exact
    segment test; ``smap`` is then required): a step that meets no box crosses no
    configuration of rank J* < 6 the map encloses.
    """
    path = np.asarray(path, dtype=np.float64)
    if len(path) < 2:
        return np.zeros(0, dtype=bool)
    if singularity_of(robot) == "det":
        from smap_core.maps.planner import det_sign_changes

        return det_sign_changes(robot, path, samples)
    if smap is None:
        raise SmapError("the steps of a redundant arm are checked against its map: give the map")
    return np.asarray(smap.segment_intersects(path[:-1], path[1:]), dtype=bool)


def min_sigma_along(robot: Any, path: Any, samples: int = 64) -> np.ndarray:
    """(k,) the smallest ``sigma_min(J*)`` at ``samples`` points of each step of ``path`` (k+1, n), ends included."""
    path = np.asarray(path, dtype=np.float64)
    if len(path) < 2:
        return np.zeros(0)
    t = np.linspace(0.0, 1.0, samples)[None, :, None]
    pts = path[:-1, None, :] + t * (path[1:] - path[:-1])[:, None, :]
    return np.min(np.asarray(robot.sigma_min(pts)), axis=1)
