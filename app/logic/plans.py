"""The planner against its baseline, as the Planner tab and the review run them (no viser here).

``compare_plans`` is the one place the explorer runs the sequence "the S-Map planner
(``smap_core.maps.planner.plan``, Section IV-C), the manipulability baseline with the same
cost (``plan_manipulability``, Fig. 4), the baseline's crossings (``smap_core.maps.measure.
crossings``)"; the Planner tab (``app.gui.planner_panel``) and the review writer
(``app.review.writer``) both call it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from smap_core.maps.measure import crossings
from smap_core.maps.planner import plan, plan_manipulability

BASELINE_OPTIONS = ("cost", "beta_min", "beta_max", "mask", "max_iter")
"""The planner keywords the baseline shares (it has no Delta or beta*)."""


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
    with the keywords it shares (``BASELINE_OPTIONS``), then the baseline's crossings.

    Errors are the planner's (``SmapError``, one line, on bad options).
    """
    t0 = time.perf_counter()
    res = plan(smap, robot, q0, **options)
    seconds = time.perf_counter() - t0
    base = plan_manipulability(robot, q0, smap=smap, **{k: options[k] for k in BASELINE_OPTIONS if k in options})
    return PlanComparison(res, base, np.asarray(crossings(robot, base.iterates, smap=smap), dtype=bool), seconds)
