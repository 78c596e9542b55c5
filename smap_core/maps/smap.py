"""The S-Map container: boxes, provenance and queries.

An ``SMap`` is a list of boxes ``lower, upper`` (M, n) in joint space whose union encloses
every singular configuration of a search box, with a status per box and the ``Provenance``
of the computation (``smap_core/maps/provenance.py``).  The map file (HDF5, format 2) is
written and read by ``smap_core/maps/h5io.py`` and specified in docs/map-format.md.

Coordinates ``i`` with ``searched[i]`` False are *projected out* by the queries: a held
coordinate (``search_lower == search_upper``) because the map only speaks at the held
value, an unsearched one (the last joint) because the map holds for all its values.
A query whose held coordinate differs from the held value gets a ``HeldCoordinateWarning``
and the answer of the searched subspace.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from smap_core.errors import SmapError
from smap_core.maps import h5io
from smap_core.maps.h5io import FORMAT, FORMAT_VERSION, ROWS_PER_CHUNK, UncheckedMapWarning
from smap_core.maps.provenance import KEYWORDS, SINGULARITY, Provenance

if TYPE_CHECKING:  # the query kernels are imported where they are used: numba costs about 0.4 s of
    # start-up that a command which only reads a map (``smap info``) never needs
    from smap_core.maps.clearance import Clearance, SegmentCheck
    from smap_core.maps.query import BoxIndex

__all__ = ["FORMAT", "FORMAT_VERSION", "ROWS_PER_CHUNK", "SINGULARITY", "DistanceMethod", "HeldCoordinateWarning",
           "Provenance", "SMap", "SegmentMethod", "UncheckedMapWarning", "load_map", "synthetic_map"]

DistanceMethod = Literal["exact", "sphere"]
SegmentMethod = Literal["exact", "paper"]


class HeldCoordinateWarning(UserWarning):
    """A query's held coordinate differs from the value at which the map was computed."""


class SMap:
    """A singularity map: boxes whose union encloses every singular configuration.

    Boxes are kept in Morton order of their centres (``sort=True``), the order of the
    file; box indices returned by queries refer to that order.
    """

    def __init__(
        self,
        lower: np.ndarray,
        upper: np.ndarray,
        status: np.ndarray | None = None,
        *,
        joints: Sequence[str],
        search_lower: np.ndarray,
        search_upper: np.ndarray,
        searched: np.ndarray | None = None,
        provenance: Provenance | None = None,
        sort: bool = True,
        **keywords: Any,
    ) -> None:
        """Boxes ``lower, upper`` (M, n), ``status`` (M,), coordinates and search box, provenance.

        The provenance is ``provenance`` (a ``Provenance``); the keywords of the older
        spelling (``robot``, ``robot_digest``, ``robot_spec``, ``singularity``, ``criterion``,
        ``epsilon``, ``initial_splits``, ``created``, ``software_version``, ``stats``,
        ``cloud``, and any other ``Provenance`` field) still work: they are applied over
        ``provenance`` (``Provenance.from_keywords``).  New code passes ``provenance``.
        """
        unknown = sorted(set(keywords) - set(KEYWORDS) - set(Provenance.__dataclass_fields__))
        if unknown:
            raise TypeError(f"SMap() got unexpected keyword argument(s) {', '.join(map(repr, unknown))}")
        try:
            prov = Provenance.from_keywords(provenance, **keywords) if keywords or provenance is None else provenance
        except SmapError:
            raise
        except (TypeError, ValueError) as exc:
            raise SmapError(f"invalid provenance: {exc}".splitlines()[0]) from None
        search_lower = np.array(search_lower, dtype=np.float64).reshape(-1)
        search_upper = np.array(search_upper, dtype=np.float64).reshape(-1)
        n = search_lower.shape[0]
        if search_upper.shape != (n,):
            raise SmapError(f"search_upper must have shape ({n},), got {search_upper.shape}")
        if not (np.all(np.isfinite(search_lower)) and np.all(np.isfinite(search_upper))):
            raise SmapError("search box bounds must be finite")
        if np.any(search_lower > search_upper):
            raise SmapError("search box has lower > upper")
        joints = tuple(str(j) for j in joints)
        if len(joints) != n:
            raise SmapError(f"joints must name the {n} map coordinates, got {len(joints)}")
        lower = np.array(lower, dtype=np.float64)
        upper = np.array(upper, dtype=np.float64)
        if lower.ndim != 2 and lower.size == 0:
            lower = lower.reshape(0, n)
            upper = upper.reshape(0, n)
        if lower.ndim != 2 or lower.shape[1] != n or upper.shape != lower.shape:
            raise SmapError(f"boxes lower and upper must have shape (M, {n}), got {lower.shape} and {upper.shape}")
        m = lower.shape[0]
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise SmapError("box bounds must be finite")
        if np.any(lower > upper):
            raise SmapError("a box has lower > upper")
        tol = 1e-9 * np.maximum(1.0, np.abs(search_upper) + np.abs(search_lower))
        if m and (np.any(lower < search_lower - tol) or np.any(upper > search_upper + tol)):
            raise SmapError("a box lies outside the search box")
        status = np.full(m, 0, dtype=np.uint8) if status is None else np.array(status)
        if status.shape != (m,):
            raise SmapError(f"status must have shape ({m},), got {status.shape}")
        if m and (status.min() < 0 or status.max() > 2):
            raise SmapError("status values must be 0 (undecided), 1 (heuristic) or 2 (proven singular)")
        status = status.astype(np.uint8)
        if searched is None:
            searched = search_lower < search_upper
        searched = np.array(searched, dtype=bool).reshape(-1)
        if searched.shape != (n,):
            raise SmapError(f"searched must have shape ({n},), got {searched.shape}")
        if np.any(searched & (search_lower == search_upper)):
            raise SmapError("a held coordinate (search_lower == search_upper) cannot be searched")
        if prov.cloud is not None and prov.cloud.shape[1] != n:
            raise SmapError(f"cloud must have shape (P, {n}), got {prov.cloud.shape}")
        if sort and m > 1:
            sub = np.flatnonzero(searched)
            from smap_core.maps.query import morton_order  # lazy: see the imports

            order = morton_order(0.5 * (lower + upper)[:, sub], search_lower[sub], search_upper[sub])
            lower, upper, status = lower[order], upper[order], status[order]
        for a in (lower, upper, status, search_lower, search_upper, searched):
            a.setflags(write=False)
        self.lower = lower
        """(M, n) float64 box lower corners."""
        self.upper = upper
        """(M, n) float64 box upper corners."""
        self.status = status
        """(M,) uint8: 0 undecided at epsilon, 1 heuristic, 2 proven singular."""
        self.joints = joints
        self.search_lower = search_lower
        self.search_upper = search_upper
        self.searched = searched
        """(n,) bool: False for held or unsearched coordinates."""
        self.provenance = prov
        """What the map records about its making (robot, criterion, epsilon, statistics, ...)."""
        self.region: tuple[np.ndarray, np.ndarray] | None = None
        """Set by ``read_region``: the sub-box the boxes were read for (None: all)."""
        self._index: BoxIndex | None = None
        self._near: tuple[Any, float] | None = None
        self._sorted = bool(sort)
        self.format_version: int | None = None
        """The format version of the file the map was read from (None: not read from a file)."""

    # ------------------------------------------------------------------ provenance, by field
    # The provenance fields read (and, for older callers, set) as attributes of the map;
    # setting one replaces ``provenance`` by a changed copy.
    def _prov_field(name: str, doc: str):  # noqa: N805 - a helper run in the class body
        def get(self):
            return getattr(self.provenance, name)

        def set_(self, value):
            self.provenance = Provenance.from_keywords(self.provenance, **{name: value})

        return property(get, set_, doc=doc)

    robot = _prov_field("robot", "Robot preset name or spec path (``Provenance.robot``).")
    robot_digest = _prov_field("robot_digest", "sha256 of the robot description (``Provenance.robot_digest``).")
    robot_spec = _prov_field("robot_spec", "The embedded robot spec, or None (``Provenance.robot_spec``).")
    singularity = _prov_field("singularity", "The enclosed singular set, ``'det'`` or ``'rank'``.")
    criterion = _prov_field("criterion", "The search's regularity criterion (``Provenance.criterion``).")
    epsilon = _prov_field("epsilon", "The search's epsilon [rad] (``Provenance.epsilon``).")
    initial_splits = _prov_field("initial_splits", "log2 of the initial box count (``Provenance.initial_splits``).")
    created = _prov_field("created", "ISO 8601 UTC creation time (``Provenance.created``).")
    software_version = _prov_field("software_version", "smap version that computed the map.")
    cloud = _prov_field("cloud", "(P, n) pruning point cloud, or None (``Provenance.cloud``).")
    del _prov_field

    @property
    def stats(self) -> dict[str, Any]:
        """The run's statistics: ``Provenance.stats`` with ``seconds``, ``workers``, ``scenario`` (a copy)."""
        return self.provenance.all_stats()

    @stats.setter
    def stats(self, value: dict[str, Any]) -> None:
        self.provenance = Provenance.from_keywords(self.provenance, stats=value)

    # ------------------------------------------------------------------ basics
    @property
    def n(self) -> int:
        """Number of map coordinates."""
        return int(self.search_lower.shape[0])

    def __len__(self) -> int:
        return int(self.lower.shape[0])

    @property
    def held(self) -> np.ndarray:
        """(n,) bool: coordinates held at one value (search_lower == search_upper)."""
        return self.search_lower == self.search_upper

    @property
    def centre(self) -> np.ndarray:
        """(M, n) box midpoints (eq. 18's sphere centres)."""
        return 0.5 * (self.lower + self.upper)

    @property
    def radius(self) -> np.ndarray:
        """(M,) half main diagonals in the searched subspace (eq. 18's sphere radii)."""
        sub = self.searched
        return 0.5 * np.sqrt(np.sum((self.upper[:, sub] - self.lower[:, sub]) ** 2, axis=1))

    def __repr__(self) -> str:
        return (f"SMap({len(self)} boxes, joints={list(self.joints)}, robot={self.robot!r}, "
                f"criterion={self.criterion!r}, epsilon={self.epsilon:g})")

    def summary(self) -> str:
        """A few lines describing the map (``smap info MAP.h5``)."""
        counts = np.bincount(self.status, minlength=3)
        sub = self.searched
        vol_box = float(np.prod((self.search_upper - self.search_lower)[sub])) if sub.any() else 0.0
        vol = float(np.sum(np.prod((self.upper - self.lower)[:, sub], axis=1))) if len(self) else 0.0
        lines = [
            f"map         {len(self)} boxes: {counts[0]} undecided, {counts[1]} heuristic, {counts[2]} proven singular",
            f"robot       {self.robot} (digest {self.robot_digest[:16] or '-'})",
            f"singularity {SINGULARITY[self.singularity]} ({self.singularity!r})",
            f"criterion   {self.criterion}, epsilon {self.epsilon:g} rad, 2^{self.initial_splits} initial boxes",
            f"encloses    {SINGULARITY[self.singularity]}" + (" (no proof of rank loss: no status 2)" if self.singularity == "rank" else ""),
            f"created     {self.created}, smap {self.software_version}"
            + (f", scenario {self.provenance.scenario}" if self.provenance.scenario else ""),
            f"volume      {vol / vol_box if vol_box else float('nan'):.4%} of the search box (sum of box volumes)",
            "coordinates name             search lower  search upper",
        ]
        for i, name in enumerate(self.joints):
            tag = "searched" if sub[i] else ("held" if self.held[i] else "not searched (map holds for all values)")
            lines.append(f"  {i + 1}  {name:<16} {self.search_lower[i]:>12.4f}  {self.search_upper[i]:>12.4f}  {tag}")
        if np.isfinite(self.provenance.seconds):
            lines.append(f"stats       {self.provenance.seconds:.3g} s on {self.provenance.workers or '?'} workers")
        if self.format_version is not None:
            checked = "checksummed, boxes SHA-256 checked" if self.format_version >= 2 else "unchecked: no checksums"
            lines.append(f"file        map format {self.format_version} ({checked})")
        return "\n".join(lines)

    @property
    def index(self) -> BoxIndex:
        """The spatial index over the boxes (searched coordinates), built on first use."""
        if self._index is None:
            from smap_core.maps.query import BoxIndex, warn_without_numba  # lazy: see the imports

            warn_without_numba()
            sub = self.searched
            self._index = BoxIndex.build(self.lower[:, sub], self.upper[:, sub])
        return self._index

    def complete_box(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` (n,): the box inside which the map holds every box it was computed
        with: the search box, cut to ``region`` when the map was read for one
        (``read_region``: outside it, boxes are missing). Only there does a point outside
        every box count as proven free."""
        lo, hi = np.asarray(self.search_lower, float), np.asarray(self.search_upper, float)
        if self.region is not None:
            lo, hi = np.maximum(lo, self.region[0]), np.minimum(hi, self.region[1])
        return lo, hi

    def boxes_near(self, q: Any, radius: float) -> np.ndarray:
        """Indices of every box within ``radius`` of ``q`` (n,) over the searched coordinates
        (and a few farther: a superset, in no particular order), from a k-d tree of the box
        centres (``scipy.spatial.cKDTree``, built on first use): a box within ``radius`` has
        its centre within ``radius`` plus its half-diagonal, at most the largest one."""
        qs, _ = self._project(np.asarray(q, dtype=np.float64).reshape(1, -1))
        if len(self) == 0:
            return np.zeros(0, dtype=np.int64)
        if self._near is None:
            from scipy.spatial import cKDTree  # lazy: scipy.spatial costs start-up time

            sub = self.searched
            self._near = (cKDTree(0.5 * (self.lower[:, sub] + self.upper[:, sub])), float(self.radius.max()))
        tree, reach = self._near
        # the tree's float distances and the half-diagonals' err far below this slack
        r = (float(radius) + reach) * (1.0 + 1e-9) + 1e-12
        return np.asarray(tree.query_ball_point(qs[0], r), dtype=np.int64)

    @property
    def indexed(self) -> bool:
        """Whether the distance index (``index``) is built already."""
        return self._index is not None

    def _project(self, q: Any, name: str = "q") -> tuple[np.ndarray, tuple[int, ...]]:
        """Validate a configuration batch (*batch, n); return (B, k) searched part and batch shape."""
        try:
            q = np.asarray(q, dtype=np.float64)
        except (TypeError, ValueError):
            raise SmapError(f"{name} must be numbers of shape (..., {self.n})") from None
        if q.ndim == 0 or q.shape[-1] != self.n:
            raise SmapError(f"{name} must have shape (..., {self.n}) (joints {', '.join(self.joints)}), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise SmapError(f"{name} contains NaN or infinite values")
        held = self.held
        if held.any():
            off = np.abs(q[..., held] - self.search_lower[held]) > 1e-9
            if off.any():
                names = [j for j, h in zip(self.joints, held) if h]
                warnings.warn(f"{name}: held coordinate(s) {', '.join(names)} differ from the map's held value; "
                              "the answer is that of the searched subspace", HeldCoordinateWarning, stacklevel=3)
        batch = q.shape[:-1]
        return q[..., self.searched].reshape(-1, int(self.searched.sum())), batch

    # ------------------------------------------------------------------ queries
    def distance(self, q: Any, method: DistanceMethod = "exact") -> np.ndarray:
        """Signed distance of ``q`` (*batch, n) to the map, shape (*batch,); negative inside.

        ``"exact"``: Euclidean distance to the union of boxes in the searched subspace;
        inside, minus the largest inscribed-ball radius over the containing boxes (a lower
        bound of the depth).  ``"sphere"``: the paper's eq. 18-19.  +inf for an empty map.
        """
        return self.distance_and_gradient(q, method)[0]

    def distance_and_gradient(self, q: Any, method: DistanceMethod = "exact") -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (*batch,) and its unit gradient h (*batch, n), zero on unsearched axes.

        h is analytic: ``(q - p)/d`` outside (p the closest point of the nearest box),
        the outward normal of the nearest face inside; for spheres ``(q - c)/||q - c||``.
        Ties pick the lowest box index.
        """
        d, _, h = self._query(q, method)
        return d, h

    def nearest(self, q: Any, method: DistanceMethod = "exact") -> np.ndarray:
        """Index of the nearest box (the deepest containing one inside), (*batch,) int64."""
        return self._query(q, method)[1]

    def _query(self, q: Any, method: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if method not in ("exact", "sphere"):
            raise SmapError(f"method must be 'exact' or 'sphere', got {method!r}")
        qs, batch = self._project(q)
        d, idx, hs = self.index.distance(qs, method)
        h = np.zeros(batch + (self.n,))
        h[..., self.searched] = hs.reshape(batch + (hs.shape[-1],))
        return d.reshape(batch), idx.reshape(batch), h

    def contains(self, q: Any) -> np.ndarray:
        """(*batch,) bool: q lies in some box (boundary included), searched subspace."""
        return self.distance(q) <= 0.0

    def segment_hit(self, q_from: Any, q_to: Any, method: SegmentMethod = "exact") -> np.ndarray:
        """Index of a box the segment meets (``"paper"``: flags by eq. 20-22), -1 if none; (*batch,)."""
        if method not in ("exact", "paper"):
            raise SmapError(f"method must be 'exact' or 'paper', got {method!r}")
        a, batch_a = self._project(q_from, "q_from")
        b, batch_b = self._project(q_to, "q_to")
        if batch_a != batch_b:
            try:
                shape = np.broadcast_shapes(np.shape(q_from), np.shape(q_to))
            except ValueError:
                raise SmapError(f"q_from {np.shape(q_from)} and q_to {np.shape(q_to)} do not broadcast") from None
            a_full = np.broadcast_to(np.asarray(q_from, dtype=np.float64), shape)
            b_full = np.broadcast_to(np.asarray(q_to, dtype=np.float64), shape)
            a, batch_a = self._project(a_full, "q_from")
            b, _ = self._project(b_full, "q_to")
        return self.index.segment(a, b, method).reshape(batch_a)

    def segment_intersects(self, q_from: Any, q_to: Any, method: SegmentMethod = "exact") -> np.ndarray:
        """(*batch,) bool: True where the segment q_from -> q_to may touch a singular box.

        ``"exact"``: slab test of the closed segment against every box (via the index);
        ``"paper"``: eq. 20-22, which tests the infinite line through the segment against
        the spheres whose centre is near the segment (eq. 20) -- conservative for spheres.
        """
        return self.segment_hit(q_from, q_to, method) >= 0

    # ------------------------------------------------------------------ certified answers
    def certified_clearance(self, q: Any, method: DistanceMethod = "exact") -> Clearance:
        """The certified clearance of ``q`` (*batch, n): a ``Clearance`` (value, gradient, flags).

        ``value = max(0, min(d, f) - margin)``, ``d`` the map distance (``method``) and
        ``f`` the distance to the search box's faces over the *searched* joints (the box
        cut to ``region`` for a map read for one: ``complete_box``): the radius of a ball
        around ``q`` proven free of singular configurations.  Outside that box ``value``
        is 0 and ``outside`` True: nothing is certified there.
        Unlike ``distance`` (the paper's eq. 18-19 and the exact box distance), it never
        reaches beyond the region the map was computed for; see smap_core/maps/clearance.py.
        """
        if method not in ("exact", "sphere"):
            raise SmapError(f"method must be 'exact' or 'sphere', got {method!r}")
        from smap_core.maps.clearance import Clearance, clearance_kernel  # lazy: see the imports

        qs, batch = self._project(q)
        d, idx, hs = self.index.distance(qs, method)
        sub = self.searched
        lo, hi = self.complete_box()
        value, gs, f, axis, side, outside = clearance_kernel(qs, d, hs, lo[sub], hi[sub])
        grad = np.zeros(batch + (self.n,))
        grad[..., sub] = gs.reshape(batch + (gs.shape[-1],))
        coords = np.flatnonzero(sub)
        axis_map = np.where(axis >= 0, coords[np.maximum(axis, 0)] if len(coords) else -1, -1)
        return Clearance(value=value.reshape(batch), gradient=grad, distance=d.reshape(batch),
                         face_distance=f.reshape(batch), face_axis=axis_map.reshape(batch).astype(np.int64),
                         face_side=side.reshape(batch), outside=outside.reshape(batch), method=method,
                         nearest=np.asarray(idx, dtype=np.int64).reshape(batch))

    def clearance(self, q: Any, method: DistanceMethod = "exact") -> np.ndarray:
        """Certified clearance (*batch,) [rad], >= 0; 0 outside the search box (``certified_clearance``)."""
        return self.certified_clearance(q, method).value

    def clearance_and_gradient(self, q: Any, method: DistanceMethod = "exact") -> tuple[np.ndarray, np.ndarray]:
        """Certified clearance (*batch,) and the unit gradient of its active bound (*batch, n)."""
        c = self.certified_clearance(q, method)
        return c.value, c.gradient

    def segment_check(self, q_from: Any, q_to: Any, method: SegmentMethod = "exact") -> SegmentCheck:
        """The certified verdict on the segments q_from -> q_to (*batch, n): a ``SegmentCheck``.

        ``hit`` is ``segment_hit``; ``leaves`` says that the segment leaves the search box
        (cut to ``region`` for a map read for one: ``complete_box``; ``t_leave``,
        ``leave_axis``, ``leave_side`` say where), which no map certifies.
        ``free`` holds only for a segment that meets no box and stays in the search box.
        """
        from smap_core.maps.clearance import SegmentCheck, leave_kernel  # lazy: see the imports

        hit = np.asarray(self.segment_hit(q_from, q_to, method))
        a, _ = self._project(np.broadcast_to(np.asarray(q_from, dtype=np.float64), hit.shape + (self.n,)), "q_from")
        b, _ = self._project(np.broadcast_to(np.asarray(q_to, dtype=np.float64), hit.shape + (self.n,)), "q_to")
        sub = self.searched
        lo, hi = self.complete_box()
        leaves, t, axis, side = leave_kernel(a, b, lo[sub], hi[sub])
        coords = np.flatnonzero(sub)
        axis_map = np.where(axis >= 0, coords[np.maximum(axis, 0)] if len(coords) else -1, -1)
        shape = hit.shape
        return SegmentCheck(hit=hit, leaves=leaves.reshape(shape), t_leave=t.reshape(shape),
                            leave_axis=axis_map.reshape(shape).astype(np.int64), leave_side=side.reshape(shape),
                            method=method)

    def describe_face(self, axis: int, side: int) -> str:
        """``"panda_joint2 upper face (-0.5236)"``: a face of the search box, by joint name."""
        if axis < 0:
            return "no face"
        bound = self.search_upper[axis] if side > 0 else self.search_lower[axis]
        return f"{self.joints[axis]} {'upper' if side > 0 else 'lower'} face ({bound:.6g})"

    # ------------------------------------------------------------------ subsets
    def subset(self, mask: np.ndarray) -> SMap:
        """A map with the boxes selected by ``mask`` (bool (M,) or indices), same provenance."""
        mask = np.asarray(mask)
        out = SMap(self.lower[mask], self.upper[mask], self.status[mask], joints=self.joints,
                   search_lower=self.search_lower, search_upper=self.search_upper, searched=self.searched,
                   provenance=self.provenance, sort=not self._sorted)
        out._sorted = True
        return out

    def slice_mask(self, values: dict[int, float], half_thickness: float = 0.0) -> np.ndarray:
        """(M,) bool: boxes meeting the slab ``|q_i - values[i]| <= half_thickness`` for all i."""
        keep = np.ones(len(self), dtype=bool)
        for i, v in values.items():
            keep &= (self.lower[:, i] <= v + half_thickness) & (self.upper[:, i] >= v - half_thickness)
        return keep

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> None:
        """Write the map as HDF5 format 2, atomically (temporary file beside it, then rename)."""
        h5io.save(self, path)

    @staticmethod
    def read_region(path: str | os.PathLike, lower: Any, upper: Any) -> SMap:
        """The boxes of the map file meeting the closed box [lower, upper] (n,), read by chunk.

        Only the chunks whose bounding box (stored in the file's ``index`` group) meets the
        region are read, each checked against its digest.  The returned map's ``region`` is
        set; outside it, it is incomplete.
        """
        return _from_parts(h5io.read(path, (lower, upper)), path, region=(lower, upper))


def load_map(path: str | os.PathLike) -> SMap:
    """Read a map file (HDF5 format 2, or 1 with an ``UncheckedMapWarning``); SmapError if unusable.

    A format 2 file is checked: its datasets' checksums and its boxes' SHA-256 digest.
    """
    return _from_parts(h5io.read(path, None), path)


def _from_parts(parts: h5io.MapParts, path: str | os.PathLike, region: tuple[Any, Any] | None = None) -> SMap:
    try:
        out = SMap(parts.lower, parts.upper, parts.status, joints=parts.joints, search_lower=parts.search_lower,
                   search_upper=parts.search_upper, searched=parts.searched, provenance=parts.provenance, sort=False)
    except SmapError as exc:
        raise SmapError(f"{str(path)!r} is not a valid map: {exc}") from exc
    out._sorted = parts.morton
    out.format_version = parts.version
    if region is not None:
        out.region = (np.asarray(region[0], dtype=np.float64), np.asarray(region[1], dtype=np.float64))
    return out


# --------------------------------------------------------------------------- synthetic maps


def synthetic_map(
    n: int = 5,
    *,
    epsilon: float = 0.05,
    initial_splits: int = 5,
    seed: int = 0,
    search_lower: np.ndarray | None = None,
    search_upper: np.ndarray | None = None,
    joints: Sequence[str] | None = None,
) -> SMap:
    """A dyadic map of a curved sheet, for tests, benchmarks and demos (not a certified map).

    The sheet is ``f(u) = 0`` with ``u`` the coordinates scaled to [0, 1]^n,
    ``f(u) = u_1 - 0.5 - 0.2 sin(a . u + phase) - 0.1 (u_2 - 0.5)^2``, random ``a``
    and phase from ``seed``.  Boxes are bisected along their widest side (in the
    coordinates' own units, like the engine) while a Lipschitz bound cannot exclude the
    sheet; boxes whose widest side is at most ``epsilon`` are stored, status 0.
    """
    rng = np.random.default_rng(seed)
    if search_lower is None:
        search_lower = np.zeros(n)
    if search_upper is None:
        search_upper = np.ones(n)
    lo0 = np.asarray(search_lower, dtype=np.float64)
    hi0 = np.asarray(search_upper, dtype=np.float64)
    span = hi0 - lo0
    a = rng.uniform(1.0, 3.0, n) * rng.choice([-1.0, 1.0], n)
    a[0] = 0.0
    phase = rng.uniform(0, 2 * np.pi)
    lip = 0.2 * np.abs(a) * 1.001  # per-axis bound of |df/du_j|
    lip[0] += 1.0
    if n > 1:
        lip[1] += 0.1

    def f(u: np.ndarray) -> np.ndarray:
        v = u[:, 1] if n > 1 else 0.0
        return u[:, 0] - 0.5 - 0.2 * np.sin(u @ a + phase) - 0.1 * (v - 0.5) ** 2

    lo = lo0[None, :].copy()
    hi = hi0[None, :].copy()
    for _ in range(initial_splits):
        lo, hi = _bisect(lo, hi)
    kept_lo, kept_hi = [], []
    while len(lo):
        c = 0.5 * (lo + hi)
        hu = 0.5 * (hi - lo) / span
        maybe = np.abs(f((c - lo0) / span)) <= hu @ lip  # mean-value bound on the box
        lo, hi = lo[maybe], hi[maybe]
        small = (hi - lo).max(axis=1) <= epsilon
        kept_lo.append(lo[small])
        kept_hi.append(hi[small])
        lo, hi = _bisect(lo[~small], hi[~small])
    lower = np.concatenate(kept_lo) if kept_lo else np.zeros((0, n))
    upper = np.concatenate(kept_hi) if kept_hi else np.zeros((0, n))
    return SMap(lower, upper, np.zeros(len(lower), dtype=np.uint8),
                joints=tuple(joints) if joints is not None else tuple(f"joint{i + 1}" for i in range(n)),
                search_lower=lo0, search_upper=hi0, robot="synthetic", criterion="synthetic",
                epsilon=epsilon, initial_splits=initial_splits)


def _bisect(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bisect each box along its widest side (lowest axis on ties)."""
    if len(lo) == 0:
        return lo, hi
    axis = np.argmax(hi - lo, axis=1)
    rows = np.arange(len(lo))
    mid = 0.5 * (lo[rows, axis] + hi[rows, axis])
    hi1 = hi.copy()
    hi1[rows, axis] = mid
    lo2 = lo.copy()
    lo2[rows, axis] = mid
    return np.concatenate([lo, lo2]), np.concatenate([hi1, hi])
