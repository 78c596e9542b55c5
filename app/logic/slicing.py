"""Slicing a map for the 3-D map view: which boxes meet the current slice, and their drawing.

A *slice* picks three map coordinates as the view's axes and fixes every other searched
coordinate ``i`` at ``values[i]`` with a half-thickness ``h`` (the paper's Fig. 3 uses
+-0.03 rad): a box meets the slice when ``lower_i <= values[i] + h`` and
``upper_i >= values[i] - h`` for every fixed coordinate.  Unsearched coordinates (the last
joint when the map holds for all its values) and held ones are never tested: the map
speaks for all their values (unsearched) or only at the held value.

``SliceIndex`` answers this without scanning every box: the map's boxes are in Morton
order (``SMap`` keeps them so), so consecutive rows are close in joint space.  The index
stores the bounding box of each block of ``BLOCK`` consecutive rows and of each
super-block of ``SUPER`` blocks; a slice tests the super-blocks, then the blocks of those
that meet it, then only the rows of the blocks that meet it.  Building it is two passes
of ``minimum.reduceat`` (about a second for ten million boxes).

``SliceGeometry`` turns the selected boxes into what the view draws: box centres and
sizes in the view frame (each axis's search range scaled to ``VIEW_SIZE`` metres), one
colour per box by status (``smap_core.maps.palette``), boxes with the same projection merged
(keeping the strongest status).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smap_core.maps.palette import STATUS_RGB

BLOCK = 64
"""Rows per block of the slice index."""

SUPER = 64
"""Blocks per super-block of the slice index."""

VIEW_SIZE = 1.2
"""Edge length of the map view's cube, metres (each axis's search range maps onto it)."""



@dataclass(frozen=True)
class SliceIndex:
    """Two levels of block bounding boxes over a map's rows (Morton order), for slab queries."""

    lower: np.ndarray
    """(M, n) box lower corners (the map's array, not copied)."""
    upper: np.ndarray
    """(M, n) box upper corners."""
    block_lower: np.ndarray
    """(B, n) lower corner of each block of ``block`` rows."""
    block_upper: np.ndarray
    """(B, n) upper corner of each block."""
    block: int
    super_lower: np.ndarray
    """(S, n) lower corner of each super-block of ``SUPER`` blocks."""
    super_upper: np.ndarray
    """(S, n) upper corner of each super-block."""

    @classmethod
    def build(cls, lower: np.ndarray, upper: np.ndarray, *, block: int = BLOCK) -> SliceIndex:
        """Index boxes ``lower, upper`` (M, n), kept in their order (Morton order for an SMap)."""
        m, n = lower.shape
        if m == 0:
            empty = np.zeros((0, n))
            return cls(lower, upper, empty, empty, block, empty, empty)
        starts = np.arange(0, m, block)
        blo = np.minimum.reduceat(lower, starts, axis=0)
        bhi = np.maximum.reduceat(upper, starts, axis=0)
        sstarts = np.arange(0, len(blo), SUPER)
        return cls(lower, upper, blo, bhi, block, np.minimum.reduceat(blo, sstarts, axis=0),
                   np.maximum.reduceat(bhi, sstarts, axis=0))

    def __len__(self) -> int:
        return int(self.lower.shape[0])

    def query(self, coords: np.ndarray | list[int], values: np.ndarray | list[float], half_thickness: float) -> np.ndarray:
        """Row indices (sorted, int64) of the boxes meeting the slab on ``coords`` at ``values``.

        ``coords`` (k,) coordinate indices, ``values`` (k,) their values; ``k = 0`` selects all.
        """
        coords = np.asarray(coords, dtype=np.int64).reshape(-1)
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        m = len(self)
        if coords.size == 0 or m == 0:
            return np.arange(m, dtype=np.int64)
        lo_v, hi_v = values - half_thickness, values + half_thickness
        sup = np.flatnonzero(np.all((self.super_lower[:, coords] <= hi_v) & (self.super_upper[:, coords] >= lo_v), axis=1))
        blocks = _expand(sup, SUPER, len(self.block_lower))
        if blocks.size == 0:
            return np.zeros(0, dtype=np.int64)
        meet = np.all((self.block_lower[blocks[:, None], coords] <= hi_v) & (self.block_upper[blocks[:, None], coords] >= lo_v), axis=1)
        rows = _expand(blocks[meet], self.block, m)
        if rows.size == 0:
            return rows
        keep = np.all((self.lower[rows[:, None], coords] <= hi_v) & (self.upper[rows[:, None], coords] >= lo_v), axis=1)
        return rows[keep]


def _expand(groups: np.ndarray, size: int, limit: int) -> np.ndarray:
    """The members ``g * size + j`` (j < size, below ``limit``) of the groups ``groups``, in order."""
    members = (groups[:, None] * size + np.arange(size)[None, :]).reshape(-1)
    return members[members < limit]


def slice_coords(searched: np.ndarray, axes: tuple[int, int, int]) -> np.ndarray:
    """The coordinates a slice fixes: searched ones that are not axes. Shape: (k,)."""
    return np.array([i for i in range(len(searched)) if searched[i] and i not in axes], dtype=np.int64)


@dataclass(frozen=True)
class ViewFrame:
    """Maps the three axis coordinates' search ranges onto the view cube [0, VIEW_SIZE]^3."""

    axes: tuple[int, int, int]
    lo: np.ndarray
    """(3,) search-range lower bound of each axis coordinate, rad."""
    hi: np.ndarray
    """(3,) upper bound, rad."""
    size: float = VIEW_SIZE

    @classmethod
    def of(cls, search_lower: np.ndarray, search_upper: np.ndarray, axes: tuple[int, int, int],
           size: float = VIEW_SIZE) -> ViewFrame:
        ax = list(axes)
        lo = np.asarray(search_lower, dtype=np.float64)[ax].copy()
        hi = np.asarray(search_upper, dtype=np.float64)[ax].copy()
        # a degenerate range (a held coordinate as an axis) still gets a visible extent
        flat = hi - lo < 1e-12
        lo[flat] -= 0.5
        hi[flat] += 0.5
        return cls(tuple(int(a) for a in axes), lo, hi, size)

    @property
    def scale(self) -> np.ndarray:
        """(3,) metres per radian along each view axis."""
        return self.size / (self.hi - self.lo)

    def to_view(self, q3: np.ndarray) -> np.ndarray:
        """Axis-coordinate values (*batch, 3) -> view positions (*batch, 3), metres."""
        return (np.asarray(q3, dtype=np.float64) - self.lo) * self.scale

    def point(self, q: np.ndarray) -> np.ndarray:
        """Full configurations (*batch, n) -> view positions (*batch, 3)."""
        return self.to_view(np.asarray(q)[..., list(self.axes)])


@dataclass(frozen=True)
class SliceGeometry:
    """The drawing of a slice: one entry per distinct projected box."""

    centres: np.ndarray
    """(K, 3) float32 box centres in the view frame, metres."""
    sizes: np.ndarray
    """(K, 3) float32 box edge lengths in the view frame."""
    colors: np.ndarray
    """(K, 3) uint8 colours by status."""
    status: np.ndarray
    """(K,) uint8 strongest status among the merged boxes."""
    rows: np.ndarray
    """(K,) int64 one map row per drawn box."""
    total: int
    """Number of map boxes meeting the slice (before merging)."""

    def __len__(self) -> int:
        return int(self.centres.shape[0])

    def counts(self) -> np.ndarray:
        """(3,) drawn boxes per status."""
        return np.bincount(self.status, minlength=3)[:3]


def slice_geometry(lower: np.ndarray, upper: np.ndarray, status: np.ndarray, rows: np.ndarray,
                   frame: ViewFrame, *, merge: bool = True) -> SliceGeometry:
    """Project the boxes ``rows`` on the frame's axes, merge equal projections, colour by status.

    ``merge=False`` skips the merge: right when the slice fixes no coordinate, since the
    boxes of a map do not overlap and then differ in some axis coordinate.
    """
    ax = list(frame.axes)
    total = int(len(rows))
    lo3 = lower[rows][:, ax]
    hi3 = upper[rows][:, ax]
    st = status[rows]
    if merge and len(rows) > 1:
        key = np.ascontiguousarray(np.concatenate([lo3, hi3], axis=1))
        void = key.view(np.dtype((np.void, key.dtype.itemsize * 6))).ravel()
        _, first, inverse = np.unique(void, return_index=True, return_inverse=True)
        merged = np.zeros(len(first), dtype=np.uint8)
        np.maximum.at(merged, inverse.ravel(), st)
        lo3, hi3, rows, st = lo3[first], hi3[first], rows[first], merged
    vlo, vhi = frame.to_view(lo3), frame.to_view(hi3)
    return SliceGeometry(
        centres=(0.5 * (vlo + vhi)).astype(np.float32),
        sizes=np.maximum(vhi - vlo, 1e-4).astype(np.float32),
        colors=STATUS_RGB[np.minimum(st, 2)],
        status=st.astype(np.uint8),
        rows=np.asarray(rows, dtype=np.int64),
        total=total,
    )


def nice_ticks(lo: float, hi: float, count: int = 5) -> np.ndarray:
    """About ``count`` round tick values within [lo, hi]."""
    span = hi - lo
    if not np.isfinite(span) or span <= 0:
        return np.array([lo])
    raw = span / max(1, count - 1)
    mag = 10.0 ** np.floor(np.log10(raw))
    step = max(s * mag for s in (1.0, 2.0, 2.5, 5.0) if s * mag <= raw * (1 + 1e-9))  # round the step down
    first = np.ceil(lo / step - 1e-9) * step
    ticks = np.arange(first, hi + 1e-9 * step, step)
    return np.round(ticks, 10) + 0.0  # + 0.0 turns -0.0 into 0.0


UNIT_CUBE_VERTICES = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)], dtype=np.float32)
UNIT_CUBE_FACES = np.array([
    [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5],  # x = -0.5, x = +0.5
    [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],  # y = -0.5, y = +0.5
    [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],  # z = -0.5, z = +0.5
], dtype=np.uint32)
"""A unit cube centred at the origin, outward-facing triangles."""


def box_edges(centre: np.ndarray, size: np.ndarray) -> np.ndarray:
    """The 12 edges of an axis-aligned box as line segments. Shape: (12, 2, 3)."""
    c = np.asarray(centre, dtype=np.float64)
    s = 0.5 * np.asarray(size, dtype=np.float64)
    corners = c + s * (2.0 * UNIT_CUBE_VERTICES.astype(np.float64))
    pairs = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)]
    return np.stack([corners[[a, b]] for a, b in pairs])
