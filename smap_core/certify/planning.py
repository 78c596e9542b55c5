"""The planner over the whole robot: ``smap_core.maps.planner.plan`` given the path certificate.

The planner lives with the maps (layer 3) and cannot import the certificates (engine and
this layer, above it); this module hands it ``certify_path`` bound to the robot, the map
(a cache) and a budget, and the direction away from the singular set (the float
measure's gradient, ``smap_core.maps.measure``). ``smap_core.plan`` is this function.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from smap_core.certify.tube import certify_path
from smap_core.maps.planner import PlanResult
from smap_core.maps.planner import plan as _plan

STEP_BUDGET = 400
"""Boxes one step's certificate may cost (a step is a short segment: a few boxes)."""


def plan(smap: Any, robot: Any, q0: Any, *, verify: Literal["map", "certificate"] | None = None,
         budget: int = STEP_BUDGET, **options: Any) -> PlanResult:
    """The paper's planner (``smap_core.maps.planner.plan``: same options) with its steps
    verified by the path certificate (``verify="certificate"``, the default without a map)
    or by the map alone (``verify="map"``, the paper's, the default with a map). With the
    certificate ``smap`` may be None, or any map of the robot, the coarse whole-robot map
    included (a cache): the planner runs over the joint limits (and the map's search box),
    every accepted step certified free at ``delta``; ``PlanResult.certificate`` and
    ``margin`` carry the proof. ``budget``: boxes per step's certificate.
    """
    if verify is None:
        verify = "map" if smap is not None else "certificate"
    if verify != "certificate":
        return _plan(smap, robot, q0, verify=verify, **options)
    from smap_core.maps.measure import measure_and_gradient

    def certifier(path: np.ndarray, margin: float):
        return certify_path(robot, path, margin=margin, smap=smap, budget=budget)

    def away(q: np.ndarray) -> np.ndarray:
        m, g = measure_and_gradient(robot, q[None])
        return np.sign(m[0]) * g[0] if robot.singularity == "det" else g[0]

    return _plan(smap, robot, q0, verify="certificate", certifier=certifier, away=away, **options)
