"""Certified clearance and certified segment verdicts: what a map proves about a neighbourhood.

A map proves one thing: inside its search box, every singular configuration lies in one
of its boxes.  Outside the search box it proves nothing.  The paper's distance
(eq. 18-19, ``SMap.distance``) measures the distance to the boxes only, so near a face
of the search box it can exceed the radius of any ball that the map actually certifies
(a singularity may lie just beyond the face).  This module states what *is* certified.

Definitions (searched subspace, Euclidean norm; ``lo, hi`` the search box there)
-------------------------------------------------------------------------------
* face distance ``f(q) = min_j min(q_j - lo_j, hi_j - q_j)`` over the searched
  coordinates ``j``: the distance to the search box's boundary, negative outside.  The
  last joint when not searched (the map holds for all its values) and held coordinates
  (the map speaks at the held value) do not bound it.
* certified clearance ``c(q) = max(0, min(d(q), f(q)) - margin)`` for ``q`` in the search
  box, with ``d`` the map distance (exact by default, or the paper's sphere distance,
  which is at most the exact one outside the boxes): the radius of a ball centred at
  ``q`` that lies in the search box and meets no box, hence holds no singular
  configuration.  ``margin = TOL + 16 eps |c|`` covers the rounding of ``d`` and ``f``.
  Inside a box ``c = 0``.  Outside the search box ``c = 0`` and ``outside`` is True:
  nothing is certified there, not even the configuration itself.
* gradient: the unit gradient of the active term: the map distance's ``h`` when the
  boxes are nearer, else the inward normal ``+e_j`` (lower face) / ``-e_j`` (upper face)
  of the nearest face; outside the box, the inward normal of the most violated face
  (the direction back into the box).  Ties pick the map, then the lowest axis, the lower
  face first.
* segment verdict: ``hit`` the index of a box the segment meets (``SMap.segment_hit``),
  ``leaves`` whether the closed segment leaves the search box (exactly when an end point
  lies outside it, the box being convex), ``t_leave`` the first parameter ``t`` in
  [0, 1] of ``a + t (b - a)`` outside or on the way out (0 when ``a`` is outside) and the
  coordinate and face crossed there.  The segment is certified free only when it meets
  no box and stays in the search box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smap_core.maps.query import TOL

_REL = 16 * np.finfo(np.float64).eps
"""Relative rounding margin of the clearance (the exact distance is a sqrt of k squares)."""


@dataclass(frozen=True)
class Clearance:
    """The certified clearance of a batch of configurations (``SMap.certified_clearance``)."""

    value: np.ndarray
    """(*batch,) certified clearance [rad], >= 0; 0 outside the search box or in a box."""
    gradient: np.ndarray
    """(*batch, n) unit gradient of the active bound (zero on coordinates not searched)."""
    distance: np.ndarray
    """(*batch,) the map distance used (``method``, signed; the paper's eq. 18-19 for "sphere")."""
    face_distance: np.ndarray
    """(*batch,) signed distance to the search box's boundary over the searched joints (< 0 outside)."""
    face_axis: np.ndarray
    """(*batch,) int64 map coordinate of the nearest (outside: most violated) face; -1 if none."""
    face_side: np.ndarray
    """(*batch,) int8: -1 lower face, +1 upper face, 0 if none."""
    outside: np.ndarray
    """(*batch,) bool: q lies outside the search box, where nothing is certified."""
    method: str = "exact"
    nearest: np.ndarray | None = None
    """(*batch,) int64 index of the nearest box by ``method`` (the deepest containing one
    inside; ``SMap.nearest``), -1 for an empty map; from the same query."""

    @property
    def certified(self) -> np.ndarray:
        """(*batch,) bool: a ball of positive radius around q is proven free of singularities."""
        return self.value > 0

    @property
    def bound(self) -> np.ndarray:
        """(*batch,) str: "outside" (the search box), "map" (a box is nearest) or "face"."""
        out = np.where(self.face_distance < self.distance, "face", "map")
        return np.where(self.outside, "outside", out)


@dataclass(frozen=True)
class SegmentCheck:
    """The certified verdict on straight segments ``a -> b`` (``SMap.segment_check``)."""

    hit: np.ndarray
    """(*batch,) int64: index of a box the segment meets (``method``), -1 for none."""
    leaves: np.ndarray
    """(*batch,) bool: the segment leaves the search box (some point lies outside it)."""
    t_leave: np.ndarray
    """(*batch,) first parameter t in [0, 1] where the segment is outside or leaving; nan if it stays."""
    leave_axis: np.ndarray
    """(*batch,) int64 map coordinate whose face it crosses there (-1 if it stays)."""
    leave_side: np.ndarray
    """(*batch,) int8: -1 the lower face, +1 the upper face, 0 if it stays."""
    method: str = "exact"

    @property
    def free(self) -> np.ndarray:
        """(*batch,) bool: certified free: meets no box and stays in the search box."""
        return (self.hit < 0) & ~self.leaves

    @property
    def verdict(self) -> np.ndarray:
        """(*batch,) str: "free", "meets the map" (takes precedence) or "leaves the search box"."""
        out = np.where(self.leaves, "leaves the search box", "free")
        return np.where(self.hit >= 0, "meets the map", out)


def clearance_margin(c: np.ndarray | float) -> np.ndarray | float:
    """The rounding margin subtracted from ``min(d, f)``: ``TOL + 16 eps |c|``."""
    return TOL + _REL * np.abs(c)


def face_distance(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed distance of ``q`` (B, k) to the boundary of the box [lo, hi] (k,), with its face.

    Returns ``f`` (B,) (negative outside: minus the largest violation), ``axis`` (B,)
    int64 (position among the k coordinates; -1 when k = 0, with f = +inf) and ``side``
    (B,) int8 (-1 lower, +1 upper).  Exact: one rounded subtraction per coordinate.
    """
    b, k = q.shape
    if k == 0:
        return np.full(b, np.inf), np.full(b, -1, dtype=np.int64), np.zeros(b, dtype=np.int8)
    below = q - lo
    above = hi - q
    upper = above < below  # ties: the lower face first
    face = np.where(upper, above, below)
    axis = np.argmin(face, axis=1)
    rows = np.arange(b)
    side = np.where(upper[rows, axis], 1, -1).astype(np.int8)
    return face[rows, axis], axis.astype(np.int64), side


def clearance_kernel(q: np.ndarray, d: np.ndarray, h: np.ndarray, lo: np.ndarray, hi: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Certified clearance of ``q`` (B, k) from the map distance ``d`` (B,) and its gradient ``h`` (B, k).

    Returns ``(value, gradient, f, axis, side, outside)``; see the module docstring.
    """
    f, axis, side = face_distance(q, lo, hi)
    outside = f < 0
    face_bound = f < d  # ties pick the map
    c = np.minimum(d, f)
    c = c - clearance_margin(np.where(np.isfinite(c), c, 0.0))
    value = np.where(outside | ~np.isfinite(c), 0.0, np.maximum(c, 0.0))
    value = np.where(np.isinf(c) & (c > 0), np.inf, value)  # no box and no searched face: unbounded
    grad = np.array(h, dtype=np.float64, copy=True)
    use_face = (face_bound | outside) & (axis >= 0)
    if use_face.any():
        rows = np.flatnonzero(use_face)
        grad[rows] = 0.0
        grad[rows, axis[rows]] = -side[rows].astype(np.float64)  # lower face: +e_j, upper: -e_j
    return value, grad, f, axis, side, outside


def leave_kernel(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where the segments ``a -> b`` (B, k) leave the box [lo, hi] (k,).

    Returns ``leaves`` (B,) bool, ``t`` (B,) (nan where the segment stays; 0 where ``a``
    is outside), ``axis`` (B,) int64 (position among the k coordinates, -1) and ``side``
    (B,) int8.  ``leaves`` is exact (the box is convex: the closed segment stays inside
    iff both end points do); ``t`` is the float crossing parameter.
    """
    n_seg, k = a.shape
    t = np.full(n_seg, np.nan)
    axis = np.full(n_seg, -1, dtype=np.int64)
    side = np.zeros(n_seg, dtype=np.int8)
    if k == 0:
        return np.zeros(n_seg, dtype=bool), t, axis, side
    out_a = np.any((a < lo) | (a > hi), axis=1)
    out_b = np.any((b < lo) | (b > hi), axis=1)
    leaves = out_a | out_b
    if out_a.any():  # already outside at t = 0: the most violated face
        _, ax, sd = face_distance(a[out_a], lo, hi)
        t[out_a], axis[out_a], side[out_a] = 0.0, ax, sd
    exit_ = out_b & ~out_a
    if exit_.any():
        aa, bb = a[exit_], b[exit_]
        dirv = bb - aa
        with np.errstate(divide="ignore", invalid="ignore"):
            t_hi = np.where(bb > hi, (hi - aa) / dirv, np.inf)
            t_lo = np.where(bb < lo, (lo - aa) / dirv, np.inf)
        up = t_hi <= t_lo
        tj = np.where(up, t_hi, t_lo)
        ax = np.argmin(tj, axis=1)
        rows = np.arange(len(aa))
        t[exit_] = np.clip(tj[rows, ax], 0.0, 1.0)
        axis[exit_] = ax
        side[exit_] = np.where(up[rows, ax], 1, -1)
    return leaves, t, axis, side


# --------------------------------------------------------------------------- on-demand certificates
#
# The values the on-demand proofs (``smap_core.certify``) return. They live here, beside
# the map's own clearance, so that the planner (this layer) can carry them without
# importing the engine that proves them.


@dataclass(frozen=True)
class ClearanceCertificate:
    """A certified interval of the distance from ``q`` to the nearest singular configuration
    (``smap_core.certify.certify_clearance``).

    Distances are Euclidean over the searched joints (all free joints but the last, on
    which the singularities do not depend), among the configurations inside the region.
    """

    r_lo: float
    """[rad] every configuration within ``r_lo`` of ``q`` inside the region is proven
    non-singular, rounding included; 0.0 when nothing is proven."""
    r_hi: float | None
    """[rad] a singular configuration inside the region is proven to lie within ``r_hi``
    of ``q`` (two points of one segment with opposite proven signs of det J*); None when
    none was found, and always for a redundant arm (a rank loss has no sign to prove)."""
    inside: bool
    """``q`` lies in the region; when False nothing is certified (``r_lo`` 0, ``r_hi`` None)."""
    seconds: float
    """The proof's own time [s]."""
    boxes: int
    """Boxes the certificate was tried on (the work done)."""
    source: str
    """Which proof gave ``r_lo``: "boxes" (the certificates on a cover of the ball), "map"
    (the loaded map's certified clearance), "map and boxes" (the map's boxes near ``q``
    refined by the certificates: the map proves the rest) or "none"."""
    message: str
    """One line for a readout."""
    witness: tuple[np.ndarray, np.ndarray] | None = None
    """The two configurations ``(n,)`` of opposite proven det J* signs behind ``r_hi``."""

    @property
    def certified(self) -> bool:
        return self.r_lo > 0.0


@dataclass(frozen=True)
class PathCertificate:
    """The verdict on a polyline in joint space (``smap_core.certify.certify_path``)."""

    verdict: str
    """"free" (every configuration within ``margin`` of the path, inside the region, is
    proven non-singular), "crosses" (a singular configuration on the path is proven) or
    "undecided" (the proof ran out of budget, or the path leaves the region)."""
    margin: float
    """[rad] the margin certified for "free" (the one asked); 0.0 otherwise."""
    segment: int | None
    """Index of the segment (waypoint ``segment`` to ``segment + 1``) of the proven crossing,
    or of where the proof ran out; None for "free"."""
    t: float | None
    """Parameter in [0, 1] on that segment; None for "free"."""
    seconds: float
    """The proof's own time [s]."""
    boxes: int
    """Boxes the certificate was tried on."""
    message: str
    """One line."""
    witness: tuple[np.ndarray, np.ndarray] | None = None
    """For "crosses": the two configurations ``(n,)`` on the segment with opposite proven
    signs of det J* (a zero lies between them)."""

    @property
    def free(self) -> bool:
        return self.verdict == "free"


def join_path_certificates(steps: list[PathCertificate], margin: float) -> PathCertificate:
    """One certificate for a polyline from those of its segments (``steps[k]`` certifies
    segment ``k`` alone): "free" at ``margin`` when every segment is free at least at
    ``margin``, else the first that is not, with its index along the polyline."""
    seconds = float(sum(p.seconds for p in steps))
    boxes = int(sum(p.boxes for p in steps))
    for k, p in enumerate(steps):
        if p.verdict != "free" or p.margin < margin:
            return PathCertificate(p.verdict, 0.0, k, p.t, seconds, boxes, p.message, p.witness)
    return PathCertificate("free", float(margin), None, None, seconds, boxes,
                           f"free: every configuration within {margin:g} rad of the path is proven non-singular")
