"""smap_core: certified singularity maps of free-floating space robots.

The package re-exports the public names. The code lives in layers, each a subpackage that
imports only the layers below it: ``arith`` (rounding, intervals, Taylor models), ``robot``
(model and free-floating dynamics), ``maps`` (the map file, queries, planner, figures),
``engine`` (certificates and branch and bound), ``cli``. ``docs/architecture.md`` maps
the layers, the path of the data and the paper's equations to functions.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from smap_core._version import __version__
from smap_core.errors import SmapError

_LAZY = {
    "compute_map": "smap_core.engine.compute",
    "PlanResult": "smap_core.maps.planner",
    "guaranteed_path": "smap_core.maps.planner",
    "plan": "smap_core.maps.planner",
    "plan_manipulability": "smap_core.maps.planner",
    "Robot": "smap_core.robot.robot",
    "load_robot": "smap_core.robot.robot",
    "SMap": "smap_core.maps.smap",
    "load_map": "smap_core.maps.smap",
}
"""Public names imported on first use (PEP 562): ``import smap_core`` and a command that
only reads a map do not load the engine, its compiled kernels or the planner."""

if TYPE_CHECKING:  # pragma: no cover - for type checkers and readers
    from smap_core.engine.compute import compute_map
    from smap_core.maps.planner import PlanResult, guaranteed_path, plan, plan_manipulability
    from smap_core.maps.smap import SMap, load_map
    from smap_core.robot.robot import Robot, load_robot


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'smap_core' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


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
