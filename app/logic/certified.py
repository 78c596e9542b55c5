"""The explorer's on-demand certificates (``smap_core.certify``): the certified interval of
the readout and the verdict on a path (no viser here).

The readout certifies at two budgets: ``LIVE_BUDGET`` boxes while a slider or the gizmo
moves (each readout stays within about 100 ms on the server with five clients), then,
once the configuration rests, ``REST_BUDGET`` boxes, which widens ``r_lo``.  The loaded
map is the proofs' cache once its distance index is built (``MapEntry.cache``); without a
map, or on any map, the certificate holds over the robot's joint limits.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from smap_core.certify import certify_clearance, certify_path
from smap_core.errors import SmapError

LIVE_BUDGET = 32
"""Boxes tried per readout while dragging, for 5 searched joints (doubled per joint beyond):
the cover starts from the 2^k orthants of a cube around ``q`` (``smap_core.certify.ball``),
so a smaller budget proves nothing; one criterion call, tens of ms on one core."""
REST_BUDGET = 192
"""Boxes tried once the configuration rests (a larger ``r_lo``; replaced by the next move)."""
PATH_BUDGET = 20_000
"""Boxes the path certificate may try ("Certify path" runs on a thread of its own)."""
DEFAULT_MARGIN = 0.02
"""[rad] The tube's radius "Certify path" starts with."""

VERDICT_RGB = {"free": (40, 170, 80), "crosses": (220, 40, 40), "undecided": (235, 150, 20)}
"""Colour of a path by its verdict (and of the marker at the crossing or where the proof ran out)."""


@dataclass(frozen=True)
class CertifiedReadout:
    """A certificate at one configuration, as the readout shows it."""

    q: np.ndarray
    """(n,) the configuration certified."""
    r_lo: float
    r_hi: float | None
    inside: bool
    seconds: float
    boxes: int
    source: str
    budget: int
    message: str
    carried: float = 0.0
    """[rad] > 0: not a new proof but the proof at a configuration this far away, carried over
    by the triangle inequality (``carry``)."""

    def markdown_rows(self) -> str:
        """The readout's rows: the certified interval and the proof's time and work."""
        if not self.inside:
            return f"| certified interval | outside the joint limits: **nothing is certified** |\n"
        hi = "none proven" if self.r_hi is None else f"{self.r_hi:.4f}"
        if self.carried > 0:
            proof = (f"carried from the proof `{self.carried:.4f}` rad away (triangle inequality; "
                     f"{self.seconds * 1e3:.1f} ms, {self.boxes} boxes there)")
        else:
            proof = f"{self.seconds * 1e3:.1f} ms, {self.boxes} boxes ({self.source}; budget {self.budget})"
        return (f"| certified interval [r_lo, r_hi] | **[`{self.r_lo:.4f}`, `{hi}`] rad** |\n"
                f"| proof | {proof} |\n")


CARRY_FRACTION = 0.5
"""A proof is carried to a configuration closer than this fraction of its ``r_lo`` (``carry``)."""


def searched_joints(robot: Any) -> np.ndarray:
    """(n,) bool: the joints the certificates measure distances over (the free joints but the
    last, on which the singularities do not depend; ``smap_core.certify``)."""
    searched = np.asarray(robot.lower, dtype=np.float64) < np.asarray(robot.upper, dtype=np.float64)
    free = np.flatnonzero(searched)
    if free.size > 1:
        searched[free[-1]] = False
    return searched


def carry(prev: CertifiedReadout | None, q: np.ndarray, searched: np.ndarray) -> CertifiedReadout | None:
    """The certificate at ``q`` that ``prev`` implies, or None when ``q`` is too far from ``prev.q``.

    With ``d = |q - prev.q|`` over the searched joints: every configuration within
    ``prev.r_lo - d`` of ``q`` lies within ``prev.r_lo`` of ``prev.q``, so it is proven
    non-singular (inside the same region); the singular configuration proven within
    ``prev.r_hi`` of ``prev.q`` lies within ``prev.r_hi + d`` of ``q``. Both are rounded
    outward by a relative 1e-12 (far above the float error of ``d``). Only for ``d`` below
    ``CARRY_FRACTION * prev.r_lo``: farther, a new proof is worth its time. The caller checks
    that ``q`` lies in the region (else the proof says that nothing is certified).
    """
    if prev is None or not prev.inside or prev.r_lo <= 0.0:
        return None
    q = np.asarray(q, dtype=np.float64)
    d = float(np.linalg.norm((q - prev.q)[searched]))
    if d >= CARRY_FRACTION * prev.r_lo:
        return None
    r_lo = (prev.r_lo - d * (1.0 + 1e-12)) * (1.0 - 1e-12)
    r_hi = None if prev.r_hi is None else (prev.r_hi + d) * (1.0 + 1e-12)
    return CertifiedReadout(q.copy(), float(r_lo), r_hi, True, prev.seconds, prev.boxes, prev.source, prev.budget,
                            prev.message, carried=d + prev.carried)


LOCAL_RADIUS = 0.5
"""[rad] The live proofs certify in the joint limits cut to ``q +- LOCAL_RADIUS`` and cap
``r_lo`` at it (sound: the ball of that radius inside the limits lies in the cut region);
the cover then starts from a smaller cube (about 40 % less time). The live budget gives
about 0.13 rad on spatial6, far below the cap. The loaded map is the proof's cache (far
from the sheets its boxes near ``q`` are refined: ``smap_core.certify.ball.map_search``)
and its certified clearance is taken beside it (``map_clearance``): on the whole-robot map
(300 uniform configurations, one thread) ``r_lo`` is at least half the distance to the
nearest point of the sheet for 85.7 % instead of 69.0 % with the map's clearance only
taken beside the proof, median 3.8 ms against 4.8 ms, p95 8.2 ms against 5.4 ms."""

def certify_at(robot: Any, q: np.ndarray, *, cache: Any = None, budget: int = LIVE_BUDGET,
               local: bool = True) -> CertifiedReadout:
    """``certify_clearance`` at ``q`` with ``cache`` (a map or None), in the joint limits (cut to
    ``q +- LOCAL_RADIUS`` with ``r_lo`` capped at it when ``local``: the live readout, which
    stops at ``ENOUGH`` of the float distance to the nearest sign change; otherwise, at rest,
    the proof spends its whole budget)."""
    q = np.asarray(q, dtype=np.float64).copy()
    lo, hi = np.asarray(robot.lower, dtype=np.float64), np.asarray(robot.upper, dtype=np.float64)
    budget = int(budget) * 2 ** max(len(lo) - 1 - 5, 0)  # the orthants of 6 searched joints (spatial7) are 64
    inside = q.shape == lo.shape and bool(np.all((q >= lo) & (q <= hi)))
    source = None
    if local and inside:
        region = (np.maximum(q - LOCAL_RADIUS, lo), np.minimum(q + LOCAL_RADIUS, hi))
        c = certify_clearance(robot, q, region=region, smap=cache, budget=int(budget))
        r_lo = min(float(c.r_lo), LOCAL_RADIUS)
        r_map = map_clearance(cache, q, robot)
        if r_map > r_lo:
            r_lo, source = r_map, "map"
    else:
        c = certify_clearance(robot, q, smap=cache, budget=int(budget), enough=None)  # at rest: the whole budget
        r_lo = float(c.r_lo)
    return CertifiedReadout(q, r_lo, None if c.r_hi is None else float(c.r_hi), bool(c.inside),
                            float(c.seconds), int(c.boxes), source or str(c.source), int(budget), str(c.message))


def map_clearance(smap: Any, q: np.ndarray, robot: Any) -> float:
    """The map's certified clearance at ``q`` [rad] (``SMap.certified_clearance``: a ball in its search
    box, itself in the joint limits, meeting none of its boxes), 0 outside it or when the map holds
    a joint the certificates measure over (its ball would lie in a slice only), as the certificates'
    own use of a map as cache (``smap_core.certify``)."""
    if smap is None or np.any(np.asarray(smap.held) & searched_joints(robot)):
        return 0.0
    c = smap.certified_clearance(q)
    return 0.0 if bool(c.outside) else max(float(c.value), 0.0)


@dataclass(frozen=True)
class PathVerdict:
    """A path certificate with what the map view draws of it."""

    path: np.ndarray
    """(m, n) the waypoints certified."""
    verdict: str
    margin: float
    segment: int | None
    t: float | None
    seconds: float
    boxes: int
    message: str

    @property
    def color(self) -> tuple[int, int, int]:
        return VERDICT_RGB.get(self.verdict, (120, 120, 120))

    @property
    def point(self) -> np.ndarray | None:
        """(n,) the proven crossing, or where the proof ran out; None for "free"."""
        if self.segment is None or self.t is None or len(self.path) < 2:
            return None
        k = int(np.clip(self.segment, 0, len(self.path) - 2))
        return (1.0 - self.t) * self.path[k] + self.t * self.path[k + 1]

    def segment_colors(self) -> np.ndarray:
        """(m - 1, 3) uint8 per segment: all the verdict's colour for "free"; for "crosses" and
        "undecided" the segment of the crossing (or of the open piece) in the verdict's colour,
        the others grey (the verdict is about the whole path, not about them one by one)."""
        m = max(len(self.path) - 1, 0)
        if self.verdict == "free":
            return np.tile(np.array(self.color, dtype=np.uint8), (m, 1))
        out = np.tile(np.array((150, 150, 160), dtype=np.uint8), (m, 1))
        if self.segment is not None and 0 <= self.segment < m:
            out[self.segment] = self.color
        return out

    def markdown(self) -> str:
        where = ""
        if self.verdict != "free" and self.segment is not None:
            where = f" at segment {self.segment} (t = {self.t:.3f})"
        head = {"free": f"**free** with margin `{self.margin:g}` rad", "crosses": "**crosses** a singular configuration (proven)",
                "undecided": "**undecided** (the proof ran out)"}.get(self.verdict, self.verdict)
        return (f"path certificate: {head}{where}; {len(self.path)} waypoints, {self.boxes:,} boxes, "
                f"{self.seconds * 1e3:.0f} ms. {self.message}")


def certify_polyline(robot: Any, path: Any, margin: float, *, cache: Any = None,
                     budget: int = PATH_BUDGET) -> PathVerdict:
    """``certify_path`` over the joint limits; ``SmapError`` (one line) for a path of fewer than two waypoints."""
    path = np.asarray(path, dtype=np.float64)
    if path.ndim != 2 or len(path) < 2:
        raise SmapError("a path needs at least two waypoints")
    c = certify_path(robot, path, margin=float(margin), smap=cache, budget=int(budget))
    return PathVerdict(path.copy(), str(c.verdict), float(c.margin), c.segment, None if c.t is None else float(c.t),
                       float(c.seconds), int(c.boxes), str(c.message))
