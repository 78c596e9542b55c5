"""smap_core: certified singularity maps of free-floating space robots.

The package re-exports the public names. The code lives in layers, each a subpackage that
imports only the layers below it: ``arith`` (rounding, intervals, Taylor models), ``robot``
(model and free-floating dynamics), ``maps`` (the map file, queries, planner, figures),
``engine`` (certificates and branch and bound), ``certify`` (on-demand certified
clearance and paths; ``plan`` is its planner with the path certificate), ``cli``. ``docs/architecture.md`` maps
the layers, the path of the data and the paper's equations to functions.
"""

from __future__ import annotations

from smap_core._version import __version__
from smap_core.engine.compute import compute_map
from smap_core.errors import SmapError
from smap_core.certify import certify_clearance, certify_path, plan
from smap_core.maps.clearance import ClearanceCertificate, PathCertificate
from smap_core.maps.planner import PlanResult, guaranteed_path, plan_manipulability
from smap_core.robot.robot import Robot, load_robot
from smap_core.maps.smap import SMap, load_map

__all__ = [
    "ClearanceCertificate",
    "PathCertificate",
    "PlanResult",
    "Robot",
    "SMap",
    "SmapError",
    "__version__",
    "certify_clearance",
    "certify_path",
    "compute_map",
    "guaranteed_path",
    "load_map",
    "load_robot",
    "plan",
    "plan_manipulability",
]
