"""smap_core: certified singularity maps of free-floating space robots.

The package re-exports the public names; each concept lives in its own module
(``docs/conventions.md`` maps the paper's equations to modules).
"""

from __future__ import annotations

from smap_core._version import __version__
from smap_core.engine.compute import compute_map
from smap_core.errors import SmapError
from smap_core.maps.planner import PlanResult, guaranteed_path, plan, plan_manipulability
from smap_core.robot.robot import Robot, load_robot
from smap_core.maps.smap import SMap, load_map

__all__ = [
    "PlanResult",
    "Robot",
    "SMap",
    "SmapError",
    "__version__",
    "compute_map",
    "guaranteed_path",
    "load_map",
    "load_robot",
    "plan",
    "plan_manipulability",
]
