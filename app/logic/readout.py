"""The live numbers of the explorer's readout panel (no viser here).

``readout``: the certified clearance (distance to the boxes capped by the search box's
faces; "outside the search box: nothing is certified" outside it) beside the paper's
distances, det J* and |det J*| for a square J*; for a redundant arm (a map of
rank J* < 6) sigma_min J* and Yoshikawa's manipulability sqrt(det J* J*^T) instead
(``smap_core.maps.measure``).  ``Readout.markdown`` is the panel's table.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from smap_core.maps.measure import MEASURE, singularity_of


@dataclass(frozen=True)
class Readout:
    """The live numbers shown while dragging."""

    distance_exact: float
    distance_sphere: float
    det: float
    manipulability: float
    inside: bool
    nearest: int
    seconds: float
    """Time to compute this readout, s."""
    clearance: float = float("nan")
    """Certified clearance, rad (``SMap.clearance``): 0 outside the search box."""
    outside: bool = False
    """The configuration lies outside the map's search box: nothing is certified."""
    bound: str = ""
    """What bounds the clearance: "the map" or a face of the search box (by joint name)."""
    sigma_min: float = float("nan")
    """Smallest singular value of J*."""
    singularity: str = "det"
    """The robot's singularity notion: ``"det"`` (rows det J*, manipulability) or ``"rank"``
    (rows sigma_min J*, manipulability sqrt(det J* J*^T); det is nan)."""

    @property
    def measure(self) -> tuple[str, float]:
        """(label, value) of the singularity measure: det J*, or sigma_min J* for a redundant arm."""
        return MEASURE[self.singularity], (self.det if self.singularity == "det" else self.sigma_min)

    def markdown(self, *, indexing: bool = False, no_map: bool = False) -> str:
        """The readout table; ``indexing``: the map's distance index is still being built;
        ``no_map``: no map is open (only the robot's rows)."""
        inside = "**inside the map**" if self.inside else "outside the map"
        d_exact = "indexing..." if indexing else f"`{self.distance_exact:+.4f}` rad"
        d_sphere = "indexing..." if indexing else f"`{self.distance_sphere:+.4f}` rad"
        if self.outside:
            clear = "`0` rad: **outside the search box: nothing is certified**"
        elif np.isnan(self.clearance):
            clear = "no map"
        else:
            clear = f"`{self.clearance:.4f}` rad ({self.bound})" if self.bound else f"`{self.clearance:.4f}` rad"
        if indexing:
            inside = clear = "indexing..."
        if self.singularity == "det":
            measure = f"| det J* | `{self.det:+.4e}` |\n| manipulability | `{self.manipulability:.4e}` |\n"
        else:  # a redundant arm: no det of its 6x7 J*
            measure = (f"| sigma_min J* | `{self.sigma_min:.4e}` |\n"
                       f"| manipulability sqrt(det J* J*^T) | `{self.manipulability:.4e}` |\n")
        if no_map:
            return f"| quantity | value |\n| --- | --- |\n{measure}"
        return (
            f"| quantity | value |\n| --- | --- |\n"
            f"| certified clearance | {clear} |\n"
            f"| distance (exact) | {d_exact} |\n"
            f"| distance (sphere, eq. 18-19) | {d_sphere} |\n"
            f"{measure}"
            f"| configuration | {inside} |\n"
            f"| nearest box | `#{self.nearest}` |\n"
        )


def readout(smap: Any, robot: Any, q: np.ndarray) -> Readout:
    """Certified clearance, distances (exact and sphere), det J* (sigma_min J* for a redundant arm),
    manipulability, inside-ness and nearest box at ``q``."""
    t0 = time.perf_counter()
    q = np.asarray(q, dtype=np.float64)
    notion = singularity_of(robot)
    sv = np.asarray(robot.singular_values(q), dtype=np.float64)
    if notion == "det":
        det = float(robot.det_generalized_jacobian(q))
        manip = abs(det)
    else:  # a redundant arm: J* has no det; the product of the singular values is sqrt(det J* J*^T)
        det, manip = float("nan"), float(np.prod(sv))
    clearance, outside, bound = float("nan"), False, ""
    if smap is not None:
        c = smap.certified_clearance(q)
        clearance, outside = float(c.value), bool(c.outside)
        if not outside:
            bound = "bounded by the map" if str(c.bound) == "map" else \
                f"bounded by the search box's {smap.describe_face(int(c.face_axis), int(c.face_side))}"
    if smap is not None and len(smap):
        d_exact = float(c.distance)
        nearest = int(c.nearest)  # the same query as the clearance's
        d_sphere = float(smap.distance(q, "sphere"))
    else:
        d_exact = d_sphere = float("inf")
        nearest = -1
    return Readout(d_exact, d_sphere, det, manip, d_exact <= 0.0, nearest, time.perf_counter() - t0,
                   clearance, outside, bound, float(sv[-1]), notion)
