"""Keep a commanded joint step out of the map, as the planner does (eq. 24-27).

``keep_clear_step(smap, q, dq, beta_star=..., delta=...)``: when the certified clearance
``c_s(q)`` is below ``beta_star`` and the step ``dq`` approaches the map or a face of the
search box (``dq . h < 0``, ``h`` the unit gradient of the active bound), the component of
``dq`` along ``h`` is removed (the projection of eq. 24, which the planner applies to its
descent direction), so the motion slides along the map instead of entering it.  With
``delta > 0`` the end point is then pushed out along ``h(q*)`` by
``max(0, Delta - min(d_s, f)(q*))`` (eq. 26-27, the planner's push, aimed past the
clearance's rounding margin), which undoes the second-order drift of sliding along a
curved sheet.  First order: ``c_s(q + dq') >= c_s(q) - O(|dq|^2)`` whenever ``c_s(q) < beta_star``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from smap_core.maps.clearance import clearance_margin
from smap_core.maps.planner import _unit
from smap_core.maps.smap import SMap


@dataclass(frozen=True)
class ClearStep:
    """A step after ``keep_clear_step``."""

    dq: np.ndarray
    """The step (n,) to take."""
    projected: bool
    """Whether the component along the clearance gradient was removed (eq. 24)."""
    push: float
    """Length of the push of eq. 26-27 [rad] (0 when none)."""
    clearance: float
    """Certified clearance at the start ``q`` [rad]."""
    gradient: np.ndarray
    """Unit gradient ``h`` (n,) of the clearance's active bound at ``q``, on the moving joints."""


def keep_clear_step(smap: SMap, q: Any, dq: Any, *, beta_star: float = 0.15, delta: float = 0.0,
                    mask: Any = None, method: Literal["exact", "sphere"] = "exact") -> ClearStep:
    """``dq`` (n,) from ``q`` (n,) with its approach to the map removed near it (eq. 24) and the push of eq. 26-27.

    Only joints in ``mask`` (default: all but the map's held ones) move.  ValueError on bad shapes
    or a negative ``beta_star`` / ``delta``.
    """
    n = smap.n
    q = np.asarray(q, dtype=float)
    dq = np.asarray(dq, dtype=float)
    if q.shape != (n,) or dq.shape != (n,):
        raise ValueError(f"q and dq must have shape ({n},), got {q.shape} and {dq.shape}")
    if not (np.isfinite(beta_star) and beta_star >= 0 and np.isfinite(delta) and delta >= 0):
        raise ValueError(f"beta_star and delta must be >= 0, got {beta_star} and {delta}")
    move = ~smap.held if mask is None else np.asarray(mask, dtype=bool) & ~smap.held
    dq = np.where(move, dq, 0.0)
    c, h = smap.clearance_and_gradient(q, method)
    c = float(c)
    h = _unit(np.where(move, np.asarray(h, dtype=float), 0.0))
    projected = False
    if c < beta_star and float(dq @ h) < 0.0:  # eq. 24: near the map and approaching it: slide along it
        dq = dq - float(dq @ h) * h
        projected = True
    push = 0.0
    if delta > 0.0:
        cs = smap.certified_clearance(q + dq, method)
        target = delta + 2.0 * clearance_margin(delta)  # eq. 27 aims past the clearance's rounding margin
        push = max(0.0, target - min(float(cs.distance), float(cs.face_distance)))
        if push > 0.0:
            dq = dq + push * _unit(np.where(move, np.asarray(cs.gradient, dtype=float), 0.0))  # eq. 26
    return ClearStep(dq, projected, push, c, h)
