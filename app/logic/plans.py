"""The planner against its baseline, as the Planner tab and the review run them (no viser here).

``compare_plans`` is the one place the explorer runs the sequence "the S-Map planner
(``smap_core.plan``, Section IV-C: every step verified against the map, or by the on-demand
path certificate where no map is loaded), the manipulability baseline with the same cost
(Fig. 4), the baseline's crossings": it is the library's ``smap_core.maps.planner.
compare_plans`` (also behind ``smap plan`` and ``smap figure``), timed; the Planner tab
(``app.gui.planner_panel``) and the review writer (``app.review.writer``) both call it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from smap_core.certify import plan
from smap_core.maps import planner as _planner


@dataclass(frozen=True)
class PlanComparison:
    """The planner's run, the baseline's run from the same start, and where the baseline crosses."""

    result: Any
    """``PlanResult`` of ``plan``."""
    baseline: Any
    """``PlanResult`` of ``plan_manipulability``."""
    crossings: np.ndarray
    """(k,) bool, one per baseline step: it crosses det J* = 0 (a square J*) or steps through the map (a redundant arm)."""
    plan_seconds: float
    """Time of the planner's run alone, s."""

    @property
    def first_crossing(self) -> int | None:
        """The number (from 1) of the baseline's first crossing step, or None."""
        return int(np.argmax(self.crossings)) + 1 if self.crossings.any() else None


def compare_plans(smap: Any, robot: Any, q0: np.ndarray, options: dict[str, Any]) -> PlanComparison:
    """Run the planner from ``q0`` (n,) with ``options`` (``plan``'s keywords), then the baseline
    with the keywords it shares, then the baseline's crossings (``smap_core.maps.planner.compare_plans``).

    Errors are the planner's (``SmapError``, one line, on bad options).
    """
    seconds: list[float] = []

    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        res = plan(*args, **kwargs)
        seconds.append(time.perf_counter() - t0)
        return res

    c = _planner.compare_plans(smap, robot, q0, planner=timed, **options)
    steps = max(len(c.baseline.iterates) - 1, 0) if c.baseline is not None else 0
    cross = c.crossings if c.crossings is not None else np.zeros(steps, dtype=bool)  # a redundant arm without a map
    return PlanComparison(c.plan, c.baseline, np.asarray(cross, dtype=bool), seconds[0])
