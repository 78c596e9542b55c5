"""Queries on a map: signed distance, nearest box, gradient, segment tests (paper Section IV).

Everything here works in the map's *searched subspace*: the coordinates ``i`` with
``searched[i]`` True.  Held and unsearched coordinates are projected out by the caller
(``smap_core.maps.smap.SMap``), see docs/map-format.md.

Index
-----
``BoxIndex`` sorts the boxes by the Morton code of their centres and builds an implicit
bounding-volume hierarchy over that order: leaves of ``LEAF`` consecutive boxes, and a
complete binary tree of axis-aligned bounding boxes (AABB) above them (heap layout:
root 1, children ``2i`` and ``2i+1``).  Each node also stores the largest sphere radius
of its boxes.  A query walks the tree depth-first, nearer child first, and prunes a node
by a lower bound of the quantity it looks for, so the answer is exact while only a few
leaves are visited.  Both distances run one kernel: the metric is data (``Metric``), each
element a box grown by a radius -- the boxes with radius 0 (exact), or the centres grown by
the half diagonals (eq. 18-19).  The kernels are compiled with numba where available (plain Python
otherwise, correct but slow).

Definitions (all in the searched subspace, Euclidean norm)
----------------------------------------------------------
* exact distance, outside the union of boxes: ``min_i ||q - clip(q, lo_i, hi_i)||``;
  inside (``lo_i <= q <= hi_i`` for some ``i``, boundary included):
  ``-max_i min_j min(q_j - lo_ij, hi_ij - q_j)`` over the containing boxes, the radius of
  the largest ball centred at ``q`` inside one box: a lower bound of the depth of ``q``
  in the union.
* sphere distance (eq. 18-19): ``min_i ||q - c_i|| - r_i``, ``c_i`` the box midpoint and
  ``r_i`` half its main diagonal.
* gradient ``h``: the unit gradient of the distance.  Exact, outside:
  ``(q - p)/d`` with ``p`` the closest point of the nearest box; inside (or on the
  boundary): the outward normal of the nearest face of the deepest containing box.
  Sphere: ``(q - c)/||q - c||`` of the nearest sphere (first searched axis at the centre).
  Ties pick the box of lowest index, faces in axis order, lower face first.
* segment, exact (slab method, boundary counts as a hit, boxes inflated by ``TOL``):
  does the closed segment meet a box?  Paper (eq. 20-22): among the boxes whose sphere
  meets the segment's bounding sphere (eq. 20), does the *infinite line* pass within
  ``r_j`` of a centre (eq. 21-22)?
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

try:  # numba compiles the tree walks; without it the same code runs as plain Python
    import numba

    from smap_core import _kernel_cache  # noqa: F401  (before any kernel: the kernel cache's place, the CPU)

    _njit = numba.njit(cache=True, fastmath=False, nogil=True)
    _njit_par = numba.njit(cache=True, fastmath=False, nogil=True, parallel=True)
    _prange = numba.prange
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only without numba
    def _njit(f):
        return f

    _njit_par = _njit
    _prange = range
    HAVE_NUMBA = False

LEAF = 8
"""Boxes per leaf of the tree."""

TOL = 1e-12
"""Absolute inflation of boxes in the segment tests (conservative against rounding)."""

_STACK = 128
_PARALLEL_MIN = 256  # below this batch size the serial kernels are faster (no thread start)


# --------------------------------------------------------------------------- build


def morton_order(centres: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Permutation sorting ``centres`` (M, k) by Morton (Z-order) code within [lower, upper].

    Each coordinate is quantised to ``63 // k`` bits; ties keep their input order.
    """
    m, k = centres.shape
    if m == 0 or k == 0:
        return np.arange(m, dtype=np.int64)
    bits = max(1, min(21, 63 // k))
    span = np.where(upper > lower, upper - lower, 1.0)
    cells = np.clip(((centres - lower) / span) * (1 << bits), 0, (1 << bits) - 1).astype(np.uint64)
    code = np.zeros(m, dtype=np.uint64)
    for b in range(bits - 1, -1, -1):
        for j in range(k):
            code = (code << np.uint64(1)) | ((cells[:, j] >> np.uint64(b)) & np.uint64(1))
    return np.argsort(code, kind="stable")


def kd_order(centres: np.ndarray, leaf: int) -> np.ndarray:
    """Permutation laying ``centres`` (M, k) out as a median-split k-d tree in heap order.

    Level by level, the boxes of each node's range (``leaf * 2^depth`` positions) are split
    at the range's middle position along the widest extent of their centres (quickselect:
    the first half holds the smaller coordinates) and go to the left and right children.
    """
    m, k = centres.shape
    order = np.arange(m, dtype=np.int64)
    if m <= leaf or k == 0:
        return order
    n_leaves = 1
    while n_leaves * leaf < m:
        n_leaves *= 2
    size = n_leaves * leaf
    if HAVE_NUMBA:
        _kd_build(np.ascontiguousarray(centres, dtype=np.float64), order, leaf, size)
        return order
    pos = np.arange(m)
    while size > leaf:
        c = centres[order]
        seg = pos // size
        nseg = int(seg[-1]) + 1
        lo = np.full((nseg, k), np.inf)
        hi = np.full((nseg, k), -np.inf)
        np.minimum.at(lo, seg, c)
        np.maximum.at(hi, seg, c)
        axis = np.argmax(hi - lo, axis=1)
        key = c[pos, axis[seg]]
        order = order[np.lexsort((key, seg))]
        size //= 2
    return order


@_njit
def _build_nodes(lo, hi, c, r, n_leaves, nlo, nhi, nr, nclo, nchi):
    """Fill the node arrays bottom-up: leaves of LEAF consecutive boxes, then parents."""
    m, k = lo.shape
    for leaf in range(n_leaves):
        node = n_leaves + leaf
        for i in range(leaf * LEAF, min((leaf + 1) * LEAF, m)):
            for j in range(k):
                nlo[node, j] = min(nlo[node, j], lo[i, j])
                nhi[node, j] = max(nhi[node, j], hi[i, j])
                nclo[node, j] = min(nclo[node, j], c[i, j])
                nchi[node, j] = max(nchi[node, j], c[i, j])
            nr[node] = max(nr[node], r[i])
    for node in range(n_leaves - 1, 0, -1):
        a = 2 * node
        b = a + 1
        for j in range(k):
            nlo[node, j] = min(nlo[a, j], nlo[b, j])
            nhi[node, j] = max(nhi[a, j], nhi[b, j])
            nclo[node, j] = min(nclo[a, j], nclo[b, j])
            nchi[node, j] = max(nchi[a, j], nchi[b, j])
        nr[node] = max(nr[a], nr[b])


@_njit
def _kd_build(c, order, leaf, size):
    m = order.shape[0]
    k = c.shape[1]
    while size > leaf:
        half = size // 2
        for s in range(0, m, size):
            e = min(s + size, m)
            mid = s + half
            if mid >= e:
                continue  # the whole range fits in the left child
            best_axis = 0
            best_span = -1.0
            for j in range(k):
                lo = np.inf
                hi = -np.inf
                for i in range(s, e):
                    v = c[order[i], j]
                    if v < lo:
                        lo = v
                    if v > hi:
                        hi = v
                if hi - lo > best_span:
                    best_span = hi - lo
                    best_axis = j
            _select(order, c, best_axis, s, e, mid)
        size = half


@_njit
def _select(order, c, axis, lo, hi, kth):
    """Quickselect on order[lo:hi] by c[., axis]: afterwards keys before kth <= keys from kth on."""
    left = lo
    right = hi - 1
    while right > left:
        pivot = c[order[(left + right) // 2], axis]
        i = left
        j = right
        while i <= j:
            while c[order[i], axis] < pivot:
                i += 1
            while c[order[j], axis] > pivot:
                j -= 1
            if i <= j:
                t = order[i]
                order[i] = order[j]
                order[j] = t
                i += 1
                j -= 1
        if kth <= j:
            right = j
        elif kth >= i:
            left = i
        else:
            break


@dataclass(frozen=True)
class Metric:
    """A signed distance as data (``_distance_one``): elements ``[lower, upper]`` grown by ``radius``.

    The exact distance uses the boxes with radius 0; the paper's sphere distance (eq. 18-19)
    uses the centres (``lower = upper = c``) with the half diagonals as radii.
    """

    lower: np.ndarray
    """(M, k) element lower corners, tree order."""
    upper: np.ndarray
    """(M, k) element upper corners, tree order."""
    radius: np.ndarray
    """(M,) element radii."""
    node_lower: np.ndarray
    """(2P, k) lower corners of each node's element boxes' AABB."""
    node_upper: np.ndarray
    """(2P, k) upper corners of that AABB."""
    node_radius: np.ndarray
    """(2P,) largest element radius below each node."""
    depth_cap: float
    """Largest depth of a point inside an element's box (0 for point elements, inf for boxes)."""

    def args(self, index: BoxIndex) -> tuple:
        return (self.lower, self.upper, self.radius, index.perm, self.node_lower, self.node_upper,
                self.node_radius, self.depth_cap, index.n_leaves)


@dataclass(frozen=True)
class BoxIndex:
    """A bounding-volume tree over boxes, in the searched subspace (k coordinates).

    Boxes are stored in tree (Morton) order; ``perm[i]`` is the caller's index of the
    box at tree position ``i``.
    """

    lower: np.ndarray
    """(M, k) box lower corners, tree order."""
    upper: np.ndarray
    """(M, k) box upper corners, tree order."""
    centre: np.ndarray
    """(M, k) box midpoints (sphere centres, eq. 18)."""
    radius: np.ndarray
    """(M,) half main diagonals (sphere radii, eq. 18)."""
    perm: np.ndarray
    """(M,) int64: caller's index of each tree position."""
    node_lower: np.ndarray
    """(2P, k) node AABB lower corners (empty nodes: +inf)."""
    node_upper: np.ndarray
    """(2P, k) node AABB upper corners (empty nodes: -inf)."""
    node_rmax: np.ndarray
    """(2P,) largest sphere radius below each node."""
    node_clo: np.ndarray
    """(2P, k) AABB lower corners of the box centres below each node."""
    node_chi: np.ndarray
    """(2P, k) AABB upper corners of the box centres below each node."""
    n_leaves: int
    """P, a power of two."""

    @classmethod
    def build(cls, lower: np.ndarray, upper: np.ndarray, *, order: np.ndarray | None = None) -> BoxIndex:
        """Index boxes ``lower, upper`` of shape (M, k); ``order`` overrides the Morton sort."""
        lower = np.ascontiguousarray(lower, dtype=np.float64)
        upper = np.ascontiguousarray(upper, dtype=np.float64)
        m, k = lower.shape
        centre = 0.5 * (lower + upper)
        if order is None:
            order = kd_order(centre, LEAF)
        order = np.asarray(order, dtype=np.int64)
        lo, hi, c = lower[order], upper[order], centre[order]
        r = 0.5 * np.sqrt(np.sum((hi - lo) ** 2, axis=1))
        n_leaves = 1
        while n_leaves * LEAF < m:
            n_leaves *= 2
        nlo = np.full((2 * n_leaves, k), np.inf)
        nhi = np.full((2 * n_leaves, k), -np.inf)
        nr = np.zeros(2 * n_leaves)
        nclo = np.full((2 * n_leaves, k), np.inf)
        nchi = np.full((2 * n_leaves, k), -np.inf)
        _build_nodes(lo, hi, c, r, n_leaves, nlo, nhi, nr, nclo, nchi)
        return cls(lo, hi, c, r, order, nlo, nhi, nr, nclo, nchi, n_leaves)

    @property
    def size(self) -> int:
        return int(self.lower.shape[0])

    # ------------------------------------------------------------------ queries
    def _args(self):
        return (self.lower, self.upper, self.centre, self.radius, self.perm,
                self.node_lower, self.node_upper, self.node_rmax,
                self.node_clo, self.node_chi, self.n_leaves)

    def metric(self, method: str) -> Metric:
        """The distance ``method`` (``"exact"`` or ``"sphere"``) over these boxes, as data."""
        cache = self.__dict__.setdefault("_metrics", {})
        if method not in cache:
            if method == "sphere":  # eq. 18-19: the centres, grown by the half diagonals
                cache[method] = Metric(self.centre, self.centre, self.radius, self.node_clo, self.node_chi,
                                       self.node_rmax, 0.0)
            elif method == "exact":  # the boxes themselves
                cache[method] = Metric(self.lower, self.upper, np.zeros(self.size), self.node_lower,
                                       self.node_upper, np.zeros(len(self.node_rmax)), np.inf)
            else:
                raise ValueError(f"method must be 'exact' or 'sphere', got {method!r}")
        return cache[method]

    def distance(self, q: np.ndarray, method: str = "exact") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distance, nearest box (caller's index) and unit gradient for ``q`` (B, k).

        Returns ``d`` (B,), ``index`` (B,) int64 (-1 for an empty map, with d = +inf)
        and ``h`` (B, k).
        """
        q = np.ascontiguousarray(q, dtype=np.float64)
        b, k = q.shape
        d = np.empty(b)
        idx = np.empty(b, dtype=np.int64)
        h = np.zeros((b, k))
        metric = self.metric(method)
        if self.size == 0:
            d[:] = np.inf
            idx[:] = -1
            return d, idx, h
        if b >= _PARALLEL_MIN:
            # walk the queries in Morton order: neighbouring queries touch the same nodes
            order = morton_order(q, self.node_lower[1], self.node_upper[1])
            qs = np.ascontiguousarray(q[order])
            ds, ids, hs = np.empty(b), np.empty(b, dtype=np.int64), np.zeros((b, k))
            _distance_batch_par(qs, *metric.args(self), ds, ids, hs)
            d[order], idx[order], h[order] = ds, ids, hs
        else:
            _distance_batch(q, *metric.args(self), d, idx, h)
        return d, idx, h

    def segment(self, a: np.ndarray, b: np.ndarray, method: str = "exact") -> np.ndarray:
        """For segments ``a -> b`` (B, k): caller's index of a box hit, or -1 (B,) int64."""
        a = np.ascontiguousarray(a, dtype=np.float64)
        b = np.ascontiguousarray(b, dtype=np.float64)
        out = np.full(a.shape[0], -1, dtype=np.int64)
        if self.size == 0:
            return out
        paper = method == "paper"
        if a.shape[0] >= _PARALLEL_MIN:
            _segment_batch_par(a, b, *self._args(), paper, out)
        else:
            _segment_batch(a, b, *self._args(), paper, out)
        return out


# --------------------------------------------------------------------------- kernels


@_njit
def _node_dist2(q, lo, hi, node):
    """Squared distance from q to the box of row ``node`` of ``lo, hi`` (no array views)."""
    s = 0.0
    for j in range(q.shape[0]):
        a = lo[node, j]
        if q[j] < a:
            t = a - q[j]
            s += t * t
        else:
            b = hi[node, j]
            if q[j] > b:
                t = q[j] - b
                s += t * t
    return s


@_njit
def _slab(a, dirv, lo, hi, tol):
    """Does the closed segment a + t dirv, t in [0, 1], meet [lo - tol, hi + tol]?"""
    tmin = 0.0
    tmax = 1.0
    for j in range(a.shape[0]):
        lj = lo[j] - tol
        hj = hi[j] + tol
        if dirv[j] == 0.0:
            if a[j] < lj or a[j] > hj:
                return False
        else:
            t1 = (lj - a[j]) / dirv[j]
            t2 = (hj - a[j]) / dirv[j]
            if t1 > t2:
                t1, t2 = t2, t1
            if t1 > tmin:
                tmin = t1
            if t2 < tmax:
                tmax = t2
            if tmin > tmax:
                return False
    return True


@_njit
def _node_bound(q, nlo, nhi, nrad, depth_cap, node):
    """Lower bound of the element values below ``node`` (see ``_distance_one``)."""
    s = _node_dist2(q, nlo, nhi, node)
    if s > 0.0:
        return np.sqrt(s) - nrad[node]
    depth = np.inf  # q inside the node's box: no element is deeper than the node's box allows
    for j in range(q.shape[0]):
        dl = q[j] - nlo[node, j]
        du = nhi[node, j] - q[j]
        if dl < depth:
            depth = dl
        if du < depth:
            depth = du
    return 0.0 - (nrad[node] + min(depth, depth_cap))


@_njit
def _distance_one(q, elo, ehi, erad, perm, nlo, nhi, nrad, depth_cap, n_leaves, h):
    """One query under a metric given as data; writes the gradient into ``h``.

    Each element ``i`` is a box ``[elo_i, ehi_i]`` grown by ``erad_i``; its value is
    ``||q - clip(q, elo_i, ehi_i)|| - erad_i`` outside the box and
    ``-(erad_i + depth_i)`` inside, ``depth_i`` the distance from ``q`` to the box's nearest
    face.  With the boxes themselves and ``erad = 0`` this is the exact signed distance;
    with the centres (``elo = ehi = c``) and ``erad`` the half diagonals, eq. 18-19.
    ``nlo, nhi, nrad`` bound the elements below each node, and ``depth_cap`` bounds
    ``depth_i`` (0 for point elements).  Returns (the smallest value, its tree position);
    ties pick the lowest caller's index.
    """
    m = elo.shape[0]
    k = q.shape[0]
    st_node = np.empty(_STACK, dtype=np.int64)
    st_lb = np.empty(_STACK)
    st_node[0] = 1
    st_lb[0] = -np.inf
    sp = 1
    best = np.inf
    best_i = -1
    while sp > 0:
        sp -= 1
        node = st_node[sp]
        if st_lb[sp] > best:
            continue
        if node >= n_leaves:
            start = (node - n_leaves) * LEAF
            stop = min(start + LEAF, m)
            for i in range(start, stop):
                r = erad[i]
                lim = best + r
                # the partial squared distance already shows v_i > best: skip the element (a
                # margin of 1e-9 keeps every element whose rounded value could still tie)
                cut = lim * lim * (1.0 + 1e-9) if lim > 0.0 else 0.0
                s = 0.0
                depth = np.inf
                for j in range(k):
                    if q[j] < elo[i, j]:
                        t = elo[i, j] - q[j]
                        s += t * t
                        if s > cut:
                            break
                    elif q[j] > ehi[i, j]:
                        t = q[j] - ehi[i, j]
                        s += t * t
                        if s > cut:
                            break
                    else:
                        dl = q[j] - elo[i, j]
                        du = ehi[i, j] - q[j]
                        if dl < depth:
                            depth = dl
                        if du < depth:
                            depth = du
                if s > 0.0:
                    if s > cut:
                        continue
                    v = np.sqrt(s) - r
                else:
                    v = 0.0 - (r + depth)  # never -0.0 on a face
                if v < best or (v == best and perm[i] < perm[best_i]):
                    best = v
                    best_i = i
        else:
            c1 = 2 * node
            c2 = c1 + 1
            l1 = _node_bound(q, nlo, nhi, nrad, depth_cap, c1)
            l2 = _node_bound(q, nlo, nhi, nrad, depth_cap, c2)
            if l1 > l2:  # push the farther child first so the nearer one is walked first
                c1, c2 = c2, c1
                l1, l2 = l2, l1
            if l2 <= best:
                st_node[sp] = c2
                st_lb[sp] = l2
                sp += 1
            if l1 <= best:
                st_node[sp] = c1
                st_lb[sp] = l1
                sp += 1
    for j in range(k):
        h[j] = 0.0
    s = 0.0
    for j in range(k):
        p = min(max(q[j], elo[best_i, j]), ehi[best_i, j])
        s += (q[j] - p) * (q[j] - p)
    if s > 0.0:  # outside: (q - p)/||q - p||, p the element's closest point
        nrm = np.sqrt(s)
        for j in range(k):
            h[j] = (q[j] - min(max(q[j], elo[best_i, j]), ehi[best_i, j])) / nrm
        return best, best_i
    point = True
    for j in range(k):
        if ehi[best_i, j] > elo[best_i, j]:
            point = False
    if point:
        if k > 0:
            h[0] = 1.0  # at a point element (a sphere's centre) the direction is arbitrary: the first axis
        return best, best_i
    # inside (or on the boundary): outward normal of the nearest face, lower face first
    bj = 0
    sign = -1.0
    bm = np.inf
    for j in range(k):
        dl = q[j] - elo[best_i, j]
        du = ehi[best_i, j] - q[j]
        if dl < bm:
            bm = dl
            bj = j
            sign = -1.0
        if du < bm:
            bm = du
            bj = j
            sign = 1.0
    if k > 0:
        h[bj] = sign
    return best, best_i


@_njit
def _distance_batch(q, elo, ehi, erad, perm, nlo, nhi, nrad, depth_cap, n_leaves, d, idx, h):
    for b in range(q.shape[0]):
        dd, ii = _distance_one(q[b], elo, ehi, erad, perm, nlo, nhi, nrad, depth_cap, n_leaves, h[b])
        d[b] = dd
        idx[b] = perm[ii]


@_njit_par
def _distance_batch_par(q, elo, ehi, erad, perm, nlo, nhi, nrad, depth_cap, n_leaves, d, idx, h):
    for b in _prange(q.shape[0]):
        dd, ii = _distance_one(q[b], elo, ehi, erad, perm, nlo, nhi, nrad, depth_cap, n_leaves, h[b])
        d[b] = dd
        idx[b] = perm[ii]


@_njit
def _segment_one(a, b, lo, hi, cen, rad, perm, nlo, nhi, nr, nclo, nchi, n_leaves, paper):
    """Tree position of a box the segment a -> b meets (exact) or flags (paper), else -1."""
    m = lo.shape[0]
    k = a.shape[0]
    dirv = b - a
    mid = 0.5 * (a + b)
    ll = 0.0
    for j in range(k):
        ll += dirv[j] * dirv[j]
    length = np.sqrt(ll)
    half = 0.5 * length
    nvec = dirv / length if length > 0.0 else dirv * 0.0
    st = np.empty(_STACK, dtype=np.int64)
    st[0] = 1
    sp = 1
    while sp > 0:
        sp -= 1
        node = st[sp]
        if paper:
            if np.sqrt(_node_dist2(mid, nclo, nchi, node)) - nr[node] > half + TOL:
                continue
        elif not _slab(a, dirv, nlo[node], nhi[node], TOL):
            continue
        if node >= n_leaves:
            start = (node - n_leaves) * LEAF
            stop = min(start + LEAF, m)
            for i in range(start, stop):
                if paper:
                    s = 0.0
                    for j in range(k):
                        t = mid[j] - cen[i, j]
                        s += t * t
                    if np.sqrt(s) - rad[i] > half:  # eq. 20: candidate spheres only
                        continue
                    # eq. 21: squared distance from the centre to the infinite line
                    dot = 0.0
                    for j in range(k):
                        dot += (a[j] - cen[i, j]) * nvec[j]
                    v2 = 0.0
                    for j in range(k):
                        t = (a[j] - cen[i, j]) - dot * nvec[j]
                        v2 += t * t
                    if v2 - rad[i] * rad[i] <= 0.0:  # eq. 22
                        return i
                elif _slab(a, dirv, lo[i], hi[i], TOL):
                    return i
        else:
            st[sp] = 2 * node + 1
            st[sp + 1] = 2 * node
            sp += 2
    return -1


@_njit
def _segment_batch(a, b, lo, hi, cen, rad, perm, nlo, nhi, nr, nclo, nchi, n_leaves, paper, out):
    for s in range(a.shape[0]):
        i = _segment_one(a[s], b[s], lo, hi, cen, rad, perm, nlo, nhi, nr, nclo, nchi, n_leaves, paper)
        out[s] = perm[i] if i >= 0 else -1


@_njit_par
def _segment_batch_par(a, b, lo, hi, cen, rad, perm, nlo, nhi, nr, nclo, nchi, n_leaves, paper, out):
    for s in _prange(a.shape[0]):
        i = _segment_one(a[s], b[s], lo, hi, cen, rad, perm, nlo, nhi, nr, nclo, nchi, n_leaves, paper)
        out[s] = perm[i] if i >= 0 else -1


# --------------------------------------------------------------------------- brute force


def brute_distance(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, method: str = "exact") -> np.ndarray:
    """Reference signed distance by scanning every box (numpy, chunked); q (B, k) -> (B,).

    The brute-force version of eq. 18-19 (``method="sphere"``) and of the exact distance;
    used by the benchmark and as a cross-check, not by the queries.
    """
    q = np.asarray(q, dtype=np.float64)
    out = np.empty(q.shape[0])
    centre = 0.5 * (lower + upper)
    radius = 0.5 * np.sqrt(np.sum((upper - lower) ** 2, axis=1))
    step = max(1, 2_000_000 // max(1, lower.size))
    for s in range(0, q.shape[0], step):
        qq = q[s:s + step, None, :]
        if method == "sphere":
            out[s:s + step] = (np.sqrt(np.sum((qq - centre) ** 2, axis=-1)) - radius).min(axis=1)
        else:
            gap = np.maximum(np.maximum(lower - qq, qq - upper), 0.0)
            dout = np.sqrt(np.sum(gap**2, axis=-1))
            depth = np.minimum(qq - lower, upper - qq).min(axis=-1)
            inside = depth >= 0
            din = np.where(inside, depth, -np.inf).max(axis=1)
            out[s:s + step] = np.where(inside.any(axis=1), -din, dout.min(axis=1))
    return out


def brute_segment(a: np.ndarray, b: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                  method: str = "exact") -> np.ndarray:
    """Reference segment test scanning every box (numpy); a, b (B, k) -> (B,) bool.

    ``method="paper"`` is eq. 20-22 literally; ``"exact"`` the slab method.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    out = np.empty(a.shape[0], dtype=bool)
    centre = 0.5 * (lower + upper)
    radius = 0.5 * np.sqrt(np.sum((upper - lower) ** 2, axis=1))
    for s in range(a.shape[0]):
        qa, qb = a[s], b[s]
        qab = qb - qa
        length = np.linalg.norm(qab)
        if method == "paper":
            mid = 0.5 * (qa + qb)
            cand = np.linalg.norm(centre - mid, axis=1) - radius <= 0.5 * length  # eq. 20
            n = qab / length if length > 0 else np.zeros_like(qab)
            ap = qa - centre[cand]
            v = ap - (ap @ n)[:, None] * n
            dab = np.sum(v * v, axis=1) - radius[cand] ** 2  # eq. 21
            out[s] = bool(cand.any() and dab.min() <= 0.0)  # eq. 22
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                t1 = (lower - TOL - qa) / qab
                t2 = (upper + TOL - qa) / qab
            par = qab == 0.0
            inside_par = (qa >= lower - TOL) & (qa <= upper + TOL)
            tlo = np.where(par, np.where(inside_par, -np.inf, np.inf), np.minimum(t1, t2))
            thi = np.where(par, np.where(inside_par, np.inf, -np.inf), np.maximum(t1, t2))
            tmin = np.maximum(tlo.max(axis=1), 0.0)
            tmax = np.minimum(thi.min(axis=1), 1.0)
            out[s] = bool(np.any(tmin <= tmax))
    return out


def warn_without_numba() -> None:
    """Warn once that the tree walks run as plain Python."""
    if not HAVE_NUMBA:  # pragma: no cover
        warnings.warn("numba is not installed: map queries run as plain Python (slow)", stacklevel=3)
