"""Per-client state of the explorer and the pure logic behind its controls (no viser here).

* ``joint_bounds``: the range of each joint slider, the joint limits intersected with the
  map's search box (an unsearched coordinate keeps its full range).
* ``start_configuration``: the initial sliders, the centre of the region, moved out of the
  map if the centre lies in it (the planner needs a start outside the map).
* ``integrate_base``: the free-floating spacecraft's pose after the joints move along a
  straight path, by integrating the base twist of eq. 6 (zero momentum).
* ``readout``: the live numbers of the readout panel: the certified clearance (distance to
  the boxes capped by the search box's faces; "outside the search box: nothing is
  certified" outside it) beside the paper's distances, det J* and |det J*| for a square J*;
  for a redundant arm (a map of rank J* < 6) sigma_min J* and Yoshikawa's manipulability
  sqrt(det J* J*^T) instead (``smap_core.maps.measure``).
* ``LatestWorker``: a per-client thread that runs only the most recent request, so a
  dragged slider never piles up work.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from app.slicing import slice_coords
from smap_core.maps.measure import MEASURE, singularity_of

DEFAULT_HALF_THICKNESS = 0.03
"""Slice half-thickness, rad (the paper's Fig. 3)."""


def joint_bounds(robot: Any, smap: Any) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper), each (n,): joint limits intersected with the map's search box.

    An unsearched coordinate keeps the joint limits; an empty intersection (a map whose
    region lies outside the limits) falls back to the limits.
    """
    lo = np.asarray(robot.lower, dtype=np.float64).copy()
    hi = np.asarray(robot.upper, dtype=np.float64).copy()
    if smap is None:
        return lo, hi
    sl, su = np.asarray(smap.search_lower), np.asarray(smap.search_upper)
    searched = np.asarray(smap.searched, dtype=bool)
    held = sl == su
    ilo, ihi = np.maximum(lo, sl), np.minimum(hi, su)
    use = (searched | held) & (ilo <= ihi)
    lo[use], hi[use] = ilo[use], ihi[use]
    return lo, hi


def start_configuration(robot: Any, smap: Any, *, margin: float = 0.06, samples: int = 256, seed: int = 0) -> np.ndarray:
    """The initial configuration (n,): the centre of ``joint_bounds``, or, when the map holds
    it (distance below ``margin``), the seeded random point of the region nearest the centre
    whose distance is at least ``margin`` (the farthest one found if none is)."""
    lo, hi = joint_bounds(robot, smap)
    centre = 0.5 * (lo + hi)
    if smap is not None and smap.held.any():
        centre[smap.held] = smap.search_lower[smap.held]
    if smap is None or len(smap) == 0 or not hasattr(smap, "distance"):
        return centre
    if float(smap.distance(centre)) >= margin:
        return centre
    rng = np.random.default_rng(seed)
    pts = lo + (hi - lo) * rng.random((samples, len(lo)))
    pts[:, ~smap.searched] = centre[~smap.searched]
    d = smap.distance(pts)
    ok = d >= margin
    if not ok.any():
        return pts[int(np.argmax(d))]
    far = np.linalg.norm(pts - centre, axis=1)
    far[~ok] = np.inf
    return pts[int(np.argmin(far))]


# --------------------------------------------------------------------------- free floating


@dataclass
class BasePose:
    """Pose of the spacecraft frame S in the world: position (3,) m and quaternion wxyz (4,)."""

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    wxyz: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))

    def copy(self) -> BasePose:
        return BasePose(self.position.copy(), self.wxyz.copy())


def _rotation_from_wxyz(wxyz: np.ndarray) -> Rotation:
    w, x, y, z = wxyz
    return Rotation.from_quat([x, y, z, w])  # scipy's order is xyzw


def _wxyz_from_rotation(rot: Rotation) -> np.ndarray:
    x, y, z, w = rot.as_quat()
    return np.array([w, x, y, z])


def integrate_base(robot: Any, q_from: np.ndarray, q_to: np.ndarray, pose: BasePose, *, max_step: float = 0.01) -> BasePose:
    """Spacecraft pose after the joints move straight from ``q_from`` to ``q_to`` (n,).

    The path is cut into steps of at most ``max_step`` rad (largest joint change); on each
    step the base twist ``(v, w)`` of eq. 6 (in S, zero momentum) is evaluated at the
    step's midpoint for the step's joint change, and composed on the right of the pose:
    ``p += R v``, ``R <- R exp(w)`` (midpoint rule).  All twists are one batched call.
    """
    q_from = np.asarray(q_from, dtype=np.float64)
    q_to = np.asarray(q_to, dtype=np.float64)
    dq = q_to - q_from
    span = float(np.max(np.abs(dq))) if dq.size else 0.0
    if span == 0.0:
        return pose.copy()
    steps = max(1, int(np.ceil(span / max_step)))
    t = (np.arange(steps) + 0.5) / steps
    mids = q_from + t[:, None] * dq
    twists = np.asarray(robot.base_twist(mids, np.broadcast_to(dq / steps, mids.shape)))  # (steps, 6)
    p = pose.position.astype(np.float64).copy()
    rot = _rotation_from_wxyz(pose.wxyz)
    for v, w in zip(twists[:, :3], twists[:, 3:]):
        p = p + rot.apply(v)
        rot = rot * Rotation.from_rotvec(w)
    return BasePose(p, _wxyz_from_rotation(rot))


def pose_matrix(pose: BasePose) -> np.ndarray:
    """4x4 homogeneous transform of a pose."""
    t = np.eye(4)
    t[:3, :3] = _rotation_from_wxyz(pose.wxyz).as_matrix()
    t[:3, 3] = pose.position
    return t


def pose_from_matrix(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), wxyz (4,)) of a 4x4 transform."""
    return np.asarray(t[:3, 3], dtype=np.float64), _wxyz_from_rotation(Rotation.from_matrix(t[:3, :3]))


# --------------------------------------------------------------------------- readouts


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

    def markdown(self, *, indexing: bool = False) -> str:
        """The readout table; ``indexing``: the map's distance index is still being built."""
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
        nearest = int(smap.nearest(q))
        d_sphere = float(smap.distance(q, "sphere"))
    else:
        d_exact = d_sphere = float("inf")
        nearest = -1
    return Readout(d_exact, d_sphere, det, manip, d_exact <= 0.0, nearest, time.perf_counter() - t0,
                   clearance, outside, bound, float(sv[-1]), notion)


# --------------------------------------------------------------------------- slice state


@dataclass
class SliceState:
    """The view's axes (three map coordinates), the other coordinates' values and the thickness."""

    axes: tuple[int, int, int]
    values: np.ndarray
    """(n,) slice values; only the searched non-axis coordinates are used."""
    half_thickness: float = DEFAULT_HALF_THICKNESS
    follow_joints: bool = True
    """When True, moving a joint moves the slice value of that coordinate too."""

    def fixed(self, searched: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(coords (k,), values (k,)) that the slice fixes."""
        coords = slice_coords(searched, self.axes)
        return coords, self.values[coords]

    def contains(self, q: np.ndarray, searched: np.ndarray) -> bool:
        """Whether ``q`` lies in the slab (its marker is then drawn in full colour)."""
        coords, vals = self.fixed(searched)
        return bool(np.all(np.abs(np.asarray(q)[coords] - vals) <= self.half_thickness + 1e-12))


def default_axes(smap: Any, n: int) -> tuple[int, int, int]:
    """Three distinct coordinates for the view: searched ones first, in map order."""
    searched = list(np.flatnonzero(np.asarray(smap.searched))) if smap is not None else list(range(n))
    rest = [i for i in range(n) if i not in searched]
    pick = (searched + rest)[:3]
    while len(pick) < 3:  # fewer than three coordinates: repeat the last one
        pick.append(pick[-1])
    return (int(pick[0]), int(pick[1]), int(pick[2]))


def set_axis(axes: tuple[int, int, int], slot: int, coord: int) -> tuple[int, int, int]:
    """``axes`` with ``axes[slot] = coord``; the slot that held ``coord`` gets the old value (swap)."""
    out = list(axes)
    if coord in out:
        other = out.index(coord)
        out[other] = out[slot]
    out[slot] = coord
    return (out[0], out[1], out[2])


def parse_vector(text: str, n: int, what: str) -> np.ndarray:
    """``n`` comma- or space-separated numbers; ValueError with a one-line message otherwise."""
    parts = [p for p in text.replace(",", " ").split() if p]
    try:
        values = np.array([float(p) for p in parts], dtype=np.float64)
    except ValueError:
        raise ValueError(f"{what} must be {n} numbers, got {text!r}") from None
    if values.shape != (n,) or not np.all(np.isfinite(values)):
        raise ValueError(f"{what} must be {n} finite numbers, got {len(parts)}")
    return values


def format_vector(v: np.ndarray, digits: int = 4) -> str:
    return ", ".join(f"{x:.{digits}f}" for x in np.asarray(v, dtype=np.float64))


# --------------------------------------------------------------------------- worker


class LatestWorker:
    """A thread that runs submitted jobs one at a time, dropping all but the latest pending one.

    ``submit(key, fn)`` replaces any pending job of the same ``key`` (e.g. "readout",
    "slice"); pending jobs of different keys run in submission order.  Exceptions are
    passed to ``on_error`` and never kill the thread.
    """

    def __init__(self, name: str = "latest-worker", on_error: Callable[[BaseException], None] | None = None):
        self._cond = threading.Condition()
        self._pending: dict[str, Callable[[], None]] = {}
        self._stopped = False
        self._busy = False
        self._on_error = on_error
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, key: str, fn: Callable[[], None]) -> None:
        with self._cond:
            if self._stopped:
                return
            self._pending.pop(key, None)
            self._pending[key] = fn  # re-insert: the latest goes last
            self._cond.notify()

    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._pending and not self._stopped:
                    self._cond.wait()
                if self._stopped:
                    return
                key = next(iter(self._pending))
                fn = self._pending.pop(key)
                self._busy = True
            try:
                fn()
            except BaseException as exc:  # a bad request must not kill the worker
                if self._on_error is not None:
                    try:
                        self._on_error(exc)
                    except Exception:
                        pass
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()

    def idle(self, timeout: float = 5.0) -> bool:
        """Wait until nothing is pending or running; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._pending or self._busy:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    def stop(self) -> None:
        with self._cond:
            self._stopped = True
            self._pending.clear()
            self._cond.notify_all()
