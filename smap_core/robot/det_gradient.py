"""``det J*`` and its exact gradient by forward-mode differentiation (dual numbers).

``det_and_gradient`` composes ``J* = J_m - J_b M_b^-1 M_bm`` (eq. 8) and its derivative
from the system matrices evaluated on dual numbers, and ``d det J* = tr(adj(J*) dJ*)``
(Jacobi's formula with the adjugate). Used by the pruning's point cloud (paper III-D, eq. 17) and checked against finite
differences (``tests/engine/test_pruning.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from smap_core.arith.dual import Dual, adjugate
from smap_core.robot import dynamics


def det_and_gradient(model: Any, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``det J*(q)`` and its exact gradient ``d det J* / dq``. Shapes: (B,), (B, n).

    ``q`` has shape ``(B, n)``. The system matrices (eq. 3-5) run on dual numbers; eq. 8 is
    composed in floats with its derivative ``dJ* = dJ_m - dJ_b X - J_b M_b^-1 (dM_bm - dM_b X)``,
    ``X = M_b^-1 M_bm``; then ``d det J* = tr(adj(J*) dJ*)``.
    """
    sm = dynamics.system_matrices(model, Dual.variables(q))
    Mb, Mbm, Jb, Jm = sm.M_b, sm.M_bm, sm.J_b, sm.J_m
    X = np.linalg.solve(Mb.val, Mbm.val)
    J = Jm.val - Jb.val @ X
    # (K, B, ., .): derivative of X along each seed direction
    dX = np.linalg.solve(Mb.val[None], Mbm.tan - Mb.tan @ X[None])
    dJ = Jm.tan - Jb.tan @ X[None] - Jb.val[None] @ dX
    adj = adjugate(J)
    det = np.linalg.det(J)
    grad = np.einsum("bij,kbji->bk", adj, dJ)
    return det, grad
