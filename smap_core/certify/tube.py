"""Certified paths: ``certify_path``, the verdict on a polyline in joint space.

Method
------
1. *Region.* The region is convex: a segment stays in it when both its ends do. The
   segments before the first that leaves it are examined; if they are all free the verdict
   is "undecided" at the point where the path leaves (nothing is certified outside).
2. *Crossings* (square J* only). The float det J* at points along every segment (at most
   ``SAMPLE_STEP`` apart, ends included); where its sign changes between two neighbours,
   float bisection brackets the change and the signs at the two bracket points are proven
   (``common.prove_crossing``): opposite proven signs prove a singular configuration on
   the path between them: "crosses", with the segment and parameter, the two points as
   the witness. The float values only choose where to look.
3. *The tube.* Otherwise a branch and bound over the path parameter: each segment is cut
   into pieces whose largest coordinate change is at most ``PIECE``; a piece ``[t0, t1]``
   of segment ``a -> b`` is the box hull of its end points widened by ``margin`` on every
   searched joint (the cube of half-width ``margin`` around each point contains the
   Euclidean ball of that radius), clipped to the region, the other coordinates held at
   the piece's midpoint value (the last joint does not matter). The engine's criterion
   runs on all open pieces at once, in batches; a piece not proven is halved in ``t``,
   down to ``margin / 16`` of path length. With a map, a piece whose midpoint has a map
   clearance above half its length plus the margin is proven by the map. "free" when
   every piece is proven; "undecided" at the first piece left open when the budget is
   spent or a piece cannot be halved further.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from smap_core.certify.common import BATCH, Setting, bracket_sign_change, check_budget, map_radius, prove_crossing, setting, up
from smap_core.errors import SmapError
from smap_core.maps.clearance import PathCertificate, leave_kernel

DEFAULT_BUDGET = 4000
"""Boxes a path may cost by default (about 0.4 s on spatial6)."""
PIECE = 0.1
"""[rad] Largest change of one coordinate over an initial piece of the tube."""
SAMPLE_STEP = 0.01
"""[rad] Largest distance between the float det J* samples of the crossing search."""


def check_path(robot: Any, path: Any) -> np.ndarray:
    """``path`` as a float array ``(m, n)``, ``m >= 2``, finite; ``SmapError`` otherwise."""
    p = robot.check_q(path, "path")
    if p.ndim != 2 or len(p) < 2:
        raise SmapError(f"path must have shape (m, {robot.n}) with at least 2 waypoints, got shape {p.shape}")
    return p


def check_margin(margin: Any) -> float:
    if isinstance(margin, bool) or not isinstance(margin, (int, float, np.floating, np.integer)):
        raise SmapError(f"margin must be a positive number of radians, got {margin!r}")
    m = float(margin)
    if not (np.isfinite(m) and m > 0):
        raise SmapError(f"margin must be a positive number of radians, got {margin!r}")
    return m


def certify_path(robot: Any, path: Any, *, margin: float, region: Any = None, smap: Any = None,
                 budget: int | None = None) -> PathCertificate:
    """The verdict on the polyline ``path`` (m, n) at ``margin`` [rad] (module docstring).

    "free": every configuration within ``margin`` of the path (Euclidean over the searched
    joints) inside the region is proven non-singular; "crosses": a singular configuration
    on the path is proven (``segment``, ``t``, ``witness``); "undecided": where the proof
    ran out (``budget`` boxes, default ``DEFAULT_BUDGET``) or the path leaves the region.
    Bad input raises ``SmapError``.
    """
    start = time.perf_counter()
    st = setting(robot, region, smap)
    p = check_path(robot, path)
    margin = check_margin(margin)
    budget = check_budget(budget, DEFAULT_BUDGET)
    a, b = p[:-1], p[1:]
    leaves, t_leave, axis, _ = leave_kernel(a, b, st.lo, st.hi)
    n_seg = int(np.argmax(leaves)) if leaves.any() else len(a)

    def done(verdict: str, seg: int | None, t: float | None, boxes: int, msg: str, witness=None) -> PathCertificate:
        return PathCertificate(verdict, margin if verdict == "free" else 0.0, seg, t, time.perf_counter() - start, boxes,
                               msg, witness)

    cross = None if st.rank else find_crossing(st, a[:n_seg], b[:n_seg])
    if cross is not None:
        seg, t, wa, wb = cross
        return done("crosses", seg, t, 0, f"crosses: a singular configuration is proven on segment {seg} at t = {t:.4g}",
                    (wa, wb))
    boxes, open_seg, open_t, why = tube_search(st, a[:n_seg], b[:n_seg], margin, budget)
    if open_seg is not None:
        return done("undecided", open_seg, open_t, boxes, f"undecided at segment {open_seg}, t = {open_t:.4g}: {why}")
    if n_seg < len(a):
        j = robot.joint_names[int(axis[n_seg])]
        t = float(t_leave[n_seg])
        return done("undecided", n_seg, t, boxes, f"undecided: the path leaves the region at segment {n_seg}, t = {t:.4g} "
                    f"({j}); nothing is certified outside it")
    return done("free", None, None, boxes, f"free: every configuration within {margin:g} rad of the path is proven "
                f"non-singular ({boxes} boxes)")


def find_crossing(st: Setting, a: np.ndarray, b: np.ndarray) -> tuple[int, float, np.ndarray, np.ndarray] | None:
    """The first proven crossing of det J* = 0 on the segments ``a -> b`` (k, n): ``(segment,
    t, point, point)``, or None (module docstring, step 2)."""
    if len(a) == 0:
        return None
    S = st.searched
    length = np.linalg.norm(np.where(S, b - a, 0.0), axis=1)
    counts = np.maximum(2, np.ceil(length / SAMPLE_STEP).astype(int) + 1)
    seg = np.repeat(np.arange(len(a)), counts)
    t = np.concatenate([np.linspace(0.0, 1.0, c) for c in counts])
    pts = a[seg] + t[:, None] * (b - a)[seg]
    det = st.robot.det_generalized_jacobian(pts)
    s = np.sign(det)
    change = np.flatnonzero((s[:-1] != s[1:]) & (seg[:-1] == seg[1:]))
    # a zero or a change exactly at a waypoint shows within one segment (both ends are sampled)
    if change.size == 0:
        return None
    change = change[:256]
    pa, pb = pts[change], pts[change + 1]
    for qa, qb in (bracket_sign_change(st.robot.det_generalized_jacobian, pa, pb, steps=20), (pa, pb)):
        ok = prove_crossing(st, qa, qb)
        if ok.any():
            i = int(np.flatnonzero(ok)[0])
            k = int(seg[change[i]])
            d = b[k] - a[k]
            j = int(np.argmax(np.abs(d)))
            t_mid = float(np.clip((0.5 * (qa[i, j] + qb[i, j]) - a[k, j]) / d[j], 0.0, 1.0)) if d[j] != 0 else 0.0
            return k, t_mid, qa[i].copy(), qb[i].copy()
    return None


def tube_search(st: Setting, a: np.ndarray, b: np.ndarray, margin: float, budget: int
                ) -> tuple[int, int | None, float | None, str]:
    """Branch and bound over the path parameter (module docstring, step 3).

    Returns ``(boxes tried, segment, t, why)``: segment and t of the first open piece, or
    None when every piece is proven.
    """
    S = st.searched
    if len(a) == 0:
        return 0, None, None, ""
    ext = np.max(np.abs(np.where(S, b - a, 0.0)), axis=1)
    counts = np.maximum(1, np.ceil(ext / PIECE).astype(int))
    seg = np.repeat(np.arange(len(a)), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    k = np.arange(len(seg)) - first
    t0, t1 = k / counts[seg], (k + 1) / counts[seg]
    length = np.linalg.norm(np.where(S, b - a, 0.0), axis=1)
    min_dt = np.where(length > 0, margin / 16 / np.where(length > 0, length, 1.0), np.inf)
    tried = 0
    if st.smap is not None:  # the map's balls first: a piece within them needs no box
        mid = a[seg] + (0.5 * (t0 + t1))[:, None] * (b - a)[seg]
        keep = map_radius(st, mid) <= up(0.5 * (t1 - t0) * length[seg] + margin)
        seg, t0, t1 = seg[keep], t0[keep], t1[keep]
    while len(seg):
        if tried >= budget:
            i = int(np.lexsort((t0, seg))[0])
            return tried, int(seg[i]), float(t0[i]), f"the budget of {budget} boxes is spent"
        order = np.lexsort((t0, seg))[: min(4 * BATCH, budget - tried)]
        s, u0, u1 = seg[order], t0[order], t1[order]
        pa = a[s] + u0[:, None] * (b - a)[s]
        pb = a[s] + u1[:, None] * (b - a)[s]
        mid = 0.5 * (pa + pb)
        lo = np.where(S, np.minimum(pa, pb) - margin, mid)
        hi = np.where(S, np.maximum(pa, pb) + margin, mid)
        lo, hi = np.maximum(lo, np.where(S, st.lo, lo)), np.minimum(hi, np.where(S, st.hi, hi))
        ok = st.run(lo, hi)
        tried += len(order)
        failed = ~ok
        narrow = failed & ((u1 - u0) / 2 < min_dt[s])
        rest = np.ones(len(seg), dtype=bool)
        rest[order] = False
        if narrow.any():  # cannot be "free": report the earliest piece not proven
            cand = np.concatenate([np.stack([s[narrow], u0[narrow]], 1), np.stack([seg[rest], t0[rest]], 1)])
            i = int(np.lexsort((cand[:, 1], cand[:, 0]))[0])
            return tried, int(cand[i, 0]), float(cand[i, 1]), (f"no certificate at margin {margin:g} rad there "
                                                               "(a singular configuration may lie within the margin)")
        split = failed
        m = 0.5 * (u0[split] + u1[split])
        seg = np.concatenate([seg[rest], s[split], s[split]])
        t0, t1 = np.concatenate([t0[rest], u0[split], m]), np.concatenate([t1[rest], m, u1[split]])
    return tried, None, None, ""
