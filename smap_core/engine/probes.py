"""Float probes and proofs of singularity that the search runs beside the certificates.

* The float sign-change pre-pass (``sample_points``, ``sign_change_candidates``): float
  ``det J*`` at the centre and corners (or face centres) of each box. A heuristic filter:
  a sign change means no certificate can succeed, so the search skips it; nothing
  certified rests on these float values.
* Its twin for a redundant arm (``rank_sign_change``): ``det J*`` of a wide ``J*`` does
  not exist; the rank test ``pr`` proves ``det(P J*(q) Q) != 0`` on the box with ``Q =
  V[:, :m]`` of the SVD of ``J*`` at the centre, so a sign change of the float ``det(J*(q)
  Q)`` between sample points means ``pr`` cannot succeed there. Again a filter only: a
  wrong float sign costs a bisection, never a certificate.
* ``proven_singular`` is the two-sided part: a sign change of ``det J*`` between two
  points of a box, each sign proven by interval Gaussian elimination at the point, proves
  that the box contains a singular configuration (``det J*`` is continuous, the box is
  connected). There is no such proof for ``rank J* < m``: where ``J*`` is wide a sign
  change of ``det(J* Q)`` says nothing about the rank of ``J*`` (its rank-deficient set has
  codimension ``n - m + 1 >= 2``, no sign to change), so rank maps have no status 2.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from smap_core.arith import interval_det
from smap_core.arith.algebra import distinct_rows
from smap_core.arith.interval import Interval
from smap_core.engine.boxes import corner_points, var_axes
from smap_core.robot import interval_tape
from smap_core.robot.model import ChainModel


def det_sign(A: Interval) -> np.ndarray:
    """Rigorous sign of det of every member of a batch of interval matrices ``(K, d, d)``.

    The vectorized reference of ``smap_core.arith.interval_det.det_sign`` (compiled, the
    same operations bit for bit), which ``point_det_sign`` runs.

    Interval Gaussian elimination with partial pivoting on the midpoints: ``det`` lies
    in ``parity * prod(pivots)``; returns +1 or -1 where every pivot interval excludes 0,
    else 0 (unknown). Returns shape ``(K,)``, int8. An entry whose multiplier or row
    entry is exactly ``[0, 0]`` is left as it is (the exact result), not rounded outward:
    the robot's matrices have many structural zeros.
    """
    lo, hi = A.lo.copy(), A.hi.copy()
    K, d = lo.shape[0], lo.shape[-1]
    rows = np.arange(K)
    sign = np.ones(K, dtype=np.int8)
    known = np.ones(K, dtype=bool)
    for k in range(d):
        mid = 0.5 * (lo[:, k:, k] + hi[:, k:, k])
        piv = np.argmax(np.abs(mid), axis=1) + k
        swap = piv != k
        sign[swap] *= -1
        for arr in (lo, hi):
            row_k, row_p = arr[rows, k].copy(), arr[rows, piv].copy()
            arr[rows, k], arr[rows, piv] = row_p, row_k
        plo, phi = lo[:, k, k], hi[:, k, k]
        nonzero = (plo > 0) | (phi < 0)
        known &= nonzero
        sign[phi < 0] *= -1
        if k == d - 1:
            break
        # Where the pivot may vanish the answer is already "unknown"; divide by 1 there.
        p = Interval._make(np.where(nonzero, plo, 1.0), np.where(nonzero, phi, 1.0))
        col = Interval._make(lo[:, k + 1 :, k], hi[:, k + 1 :, k]) / p[:, None]
        row = Interval._make(lo[:, k, k + 1 :], hi[:, k, k + 1 :])
        old = Interval._make(lo[:, k + 1 :, k + 1 :], hi[:, k + 1 :, k + 1 :])
        sub = old - col[:, :, None] * row[:, None, :]
        # An exact zero multiplier or row entry leaves the entry unchanged, exactly.
        zero_col = (lo[:, k + 1 :, k] == 0) & (hi[:, k + 1 :, k] == 0)
        zero_row = (lo[:, k, k + 1 :] == 0) & (hi[:, k, k + 1 :] == 0)
        keep = zero_col[:, :, None] | zero_row[:, None, :]
        lo[:, k + 1 :, k + 1 :], hi[:, k + 1 :, k + 1 :] = np.where(keep, old.lo, sub.lo), np.where(keep, old.hi, sub.hi)
    return np.where(known, sign, 0).astype(np.int8)


def point_det_sign(model: ChainModel, q: np.ndarray) -> np.ndarray:
    """Rigorous sign of det J* at configurations ``q (K, n)`` (0 where not decided).

    Uses ``sign det A = sign det J*`` (``det M_b > 0``), ``A`` enclosed on the point box.
    """
    if len(q) == 0:
        return np.zeros(0, dtype=np.int8)
    return interval_det.det_sign(interval_tape.a_matrix(model, Interval.point(q)))  # dynamics.a_matrix, replayed compiled


CORNER_MAX_AXES = 3
"""Boxes with at most this many varying coordinates are sampled at their corners."""


def sample_points(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Sample points of each box: centre and corners, or centre and face centres.

    With ``v`` varying coordinates: ``1 + 2^v`` points (centre and corners) where
    ``v <= CORNER_MAX_AXES``, else ``1 + 2 v`` (centre and face centres). Shape: (B, S, n).
    The corners find sign changes the face centres miss (a sheet crossing a box near an
    edge), so fewer certification attempts are wasted: on planar3 (v = 3) the map took
    ~20 % less time. In 5 dimensions the 32 corners cost more than they save (spatial6:
    43.6 s against 38.6 s with face centres).
    """
    c = 0.5 * (lo + hi)
    r = 0.5 * (hi - lo)
    axes = var_axes(lo, hi)
    if len(axes) <= CORNER_MAX_AXES:
        return np.concatenate([c[:, None], corner_points(lo, hi, axes)], axis=1)
    pts = [c]
    for i in axes:
        for s in (-1.0, 1.0):
            p = c.copy()
            p[:, i] = c[:, i] + s * r[:, i]
            pts.append(np.clip(p, lo, hi))
    return np.stack(pts, axis=1)


def sign_change_candidates(lo: np.ndarray, hi: np.ndarray, det_fn: Callable[[np.ndarray], np.ndarray],
                           samples: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Float ``det J*`` at the sample points; where it changes sign, the two extreme samples.

    A heuristic filter only (float signs are not proven): returns ``(mask (B,), q_pos (K, n),
    q_neg (K, n))`` with ``K = mask.sum()``. ``samples (B, S)``: the values where already
    known (bit for bit ``det_fn`` at those points; NaN: not known, evaluated here).
    """
    pts = sample_points(lo, hi)
    B, S, n = pts.shape
    if samples is None or samples.shape != (B, S):
        det = det_fn(pts.reshape(-1, n)).reshape(B, S)
    else:
        det = samples.copy()
        todo = np.isnan(det)
        if todo.any():
            det[todo] = det_fn(pts[todo])
    rows = np.arange(B)
    i_max, i_min = np.argmax(det, axis=1), np.argmin(det, axis=1)
    mask = (det[rows, i_max] > 0) & (det[rows, i_min] < 0)
    return mask, pts[mask, i_max[mask]], pts[mask, i_min[mask]]


def rank_probe_values(jac_fn: Callable[[np.ndarray], np.ndarray], centres: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Float ``det(J*(p) Q_b)`` at the points ``pts (B, S, n)`` of each box ``b``, ``Q_b =
    V[:, :m]`` of the SVD of ``J*`` at ``centres (B, n)`` (``jac_fn``: float ``J*``,
    ``(K, n) -> (K, m, n)``). Shape: (B, S)."""
    B, S, n = pts.shape
    Jc = jac_fn(centres)
    m = Jc.shape[-2]
    Q = np.swapaxes(np.linalg.svd(Jc)[2][:, :m, :], -1, -2)  # (B, n, m)
    J = jac_fn(pts.reshape(-1, n)).reshape(B, S, m, n)
    return np.linalg.det(J @ Q[:, None])


def rank_sign_change(lo: np.ndarray, hi: np.ndarray, jac_fn: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """Where ``rank_probe_values`` at ``sample_points`` changes sign: boxes the rank test
    ``pr`` cannot certify (a heuristic filter). Shape: (B,)."""
    pts = sample_points(lo, hi)
    val = rank_probe_values(jac_fn, 0.5 * (lo + hi), pts)
    return (val.max(axis=1) > 0) & (val.min(axis=1) < 0)


def staged_sign_change(lo: np.ndarray, hi: np.ndarray, det_fn: Callable[[np.ndarray], np.ndarray],
                       hits: np.ndarray | None = None, *, facing_corner: bool = False,
                       samples: np.ndarray | None = None) -> np.ndarray:
    """``sign_change_candidates(...)[0]`` (the same mask), evaluating fewer points; with
    ``facing_corner`` also a sign change at :func:`facing_corners` (a superset of that mask).

    First the centre and the two face centres of one axis (the one whose pair has shown a
    sign change most often so far, counted in ``hits (n,)``, which this updates); only the
    boxes without a sign change among those three get their other sample points. A sign
    change among the first three is one among all of them, and every other box has all its
    samples, so the mask is the same (but for a NaN among the later samples of a box whose
    first three change sign: the one-pass test says "no change" there, this "change"; the
    float ``det J*`` gives no NaN on finite configurations). On spatial6-fine, where most
    boxes lie on the singular sheet, the first three find most sign changes.

    ``facing_corner``: the boxes whose face centres show no sign change get one more point,
    the corner that the face centres point to (:func:`facing_corners`). The pre-pass only
    spares the criterion boxes it cannot certify (a sign change of the float ``det J*`` is
    a zero of ``det J*`` inside the convex box), so a larger mask changes no decision of
    the search, only what it costs: on the boxes the spatial6-fine search gives the
    criterion, this corner shows a sign change in 90 % of those it fails on.

    ``samples`` (B, S), where given and the boxes are sampled at their face centres: filled
    with the float ``det J*`` at every :func:`sample_points` of each box that has them all
    (those with no sign change among the first three), NaN elsewhere.
    """
    axes = var_axes(lo, hi)
    if len(axes) <= CORNER_MAX_AXES:  # corner samples (sample_points): all at once
        return sign_change_candidates(lo, hi, det_fn)[0]
    pts = sample_points(lo, hi)
    B, S, n = pts.shape
    if samples is not None:
        samples[:] = np.nan
    k = int(np.argmax(hits[axes])) if hits is not None else 0
    first = [0, 1 + 2 * k, 2 + 2 * k]
    d1 = det_fn(pts[:, first].reshape(-1, n)).reshape(B, 3)
    found = (d1.max(axis=1) > 0) & (d1.min(axis=1) < 0)
    if hits is not None:
        hits[axes[k]] += int(np.count_nonzero(found))
    rest = np.flatnonzero(~found)
    if rest.size:
        others = [i for i in range(S) if i not in first]
        d2 = det_fn(pts[rest][:, others].reshape(-1, n)).reshape(len(rest), S - 3)
        d = np.empty((len(rest), S))
        d[:, first], d[:, others] = d1[rest], d2
        if samples is not None:
            samples[rest] = d
        found[rest] = (d.max(axis=1) > 0) & (d.min(axis=1) < 0)
        if hits is not None:  # which axis's pair (with the centre) changes sign, where all are known
            for j, axis in enumerate(axes):
                trio = d[:, [0, 1 + 2 * j, 2 + 2 * j]]
                hits[axis] += int(np.count_nonzero((trio.max(axis=1) > 0) & (trio.min(axis=1) < 0)))
        if facing_corner:
            none = np.flatnonzero(~found[rest])
            if none.size:
                idx = rest[none]
                dn = d[none]
                corner = facing_corners(lo[idx], hi[idx], axes, dn)
                found[idx] = np.sign(dn[:, 0]) * det_fn(corner) < 0
    return found


def facing_corners(lo: np.ndarray, hi: np.ndarray, axes: list[int], det: np.ndarray) -> np.ndarray:
    """The corner of each box where ``det J*`` would be nearest a change of sign: along each
    varying axis, the side whose face centre has the smaller ``sign(det(c)) det``.

    ``det (B, 1 + 2 v)``: float ``det J*`` at :func:`sample_points`' centre and face centres
    (order: centre, then per axis its low and high face). Shape: (B, n); the other
    coordinates are the centre's. Where ``det J*`` is close to linear on the box this is
    where it is smallest in the centre's sign: a sheet that crosses the box away from the
    face centres crosses near it.
    """
    s = np.sign(det[:, :1])
    low, high = s * det[:, 1::2], s * det[:, 2::2]
    q = 0.5 * (lo + hi)
    q[:, axes] = np.where(high < low, hi[:, axes], lo[:, axes])
    return q


def proven_singular(model: ChainModel, lo: np.ndarray, hi: np.ndarray, det_fn: Callable[[np.ndarray], np.ndarray],
                    samples: np.ndarray | None = None) -> np.ndarray:
    """True where the box provably contains a singular configuration. Shape: (B,).

    ``det_fn`` is the float ``det J*`` (a filter): where its samples change sign, the
    signs at the two extreme samples are proven by ``point_det_sign``; opposite proven
    signs and the continuity of ``det J*`` on the connected box prove a zero inside.
    Neighbouring boxes share corners, so each distinct point is proven once. ``samples``:
    as :func:`sign_change_candidates` (the float values the search already has).
    """
    mask, q_pos, q_neg = sign_change_candidates(lo, hi, det_fn, samples)
    out = np.zeros(len(lo), dtype=bool)
    if mask.any():
        k = len(q_pos)
        both = np.concatenate([q_pos, q_neg])
        first, inverse = distinct_rows(both)
        points = both[first]
        signs = np.concatenate([point_det_sign(model, points[s : s + _POINT_CHUNK]) for s in range(0, len(points), _POINT_CHUNK)])
        s = signs[inverse]
        out[mask] = (s[:k] > 0) & (s[k:] < 0)
    return out


_POINT_CHUNK = 4096
"""Points per interval evaluation in ``proven_singular`` (larger batches gain nothing)."""


def grid_points(lo: np.ndarray, hi: np.ndarray, per_axis: int = 3) -> np.ndarray:
    """The regular grid of ``per_axis`` points along each varying coordinate of each box
    (ends included: ``per_axis = 3`` gives the corners, the face centres, the centre and
    the edge midpoints). Shape: (B, per_axis^v, n)."""
    axes = var_axes(lo, hi)
    t = np.linspace(0.0, 1.0, per_axis)
    steps = np.stack(np.meshgrid(*[t] * len(axes), indexing="ij"), axis=-1).reshape(-1, len(axes))  # (S, v)
    pts = np.repeat(0.5 * (lo + hi)[:, None], len(steps), axis=1)
    pts[:, :, axes] = lo[:, None, axes] + steps[None] * (hi - lo)[:, None, axes]
    return pts


def proven_singular_grid(model: ChainModel, lo: np.ndarray, hi: np.ndarray, det_fn: Callable[[np.ndarray], np.ndarray],
                         *, per_axis: int = 3) -> np.ndarray:
    """``proven_singular`` or, where it does not prove, the same proof from the samples of
    :func:`grid_points`: True where the box provably contains a singular configuration.

    The float ``det J*`` at the grid (``per_axis^v`` points, 243 for 5 varying coordinates)
    picks the two extreme samples where it changes sign; their signs are proven by
    ``point_det_sign`` (interval Gaussian elimination at the point), and opposite proven
    signs prove a zero of ``det J*`` inside the connected box, as in ``proven_singular``.
    More samples find sign changes the centre and face centres miss (a sheet that crosses
    near an edge or a corner). The ``2^v`` corners are tried first (a grid of 2 per axis,
    part of the 3 per axis): most boxes are proven from them, with an eighth of the float
    evaluations; the whole grid runs on the others, so every box the whole grid alone
    proves is proven. Shape: (B,).
    """
    out = proven_singular(model, lo, hi, det_fn)
    for per in (2, per_axis) if per_axis > 2 else (per_axis,):
        rest = np.flatnonzero(~out)
        if rest.size:
            out[rest] = _grid_proof(model, lo[rest], hi[rest], det_fn, per)
    return out


def _grid_proof(model: ChainModel, lo: np.ndarray, hi: np.ndarray, det_fn: Callable[[np.ndarray], np.ndarray], per_axis: int) -> np.ndarray:
    """``proven_singular_grid``'s proof from the samples of ``grid_points(lo, hi, per_axis)``. Shape: (B,)."""
    out = np.zeros(len(lo), dtype=bool)
    if not len(lo):
        return out
    pts = grid_points(lo, hi, per_axis)
    B, S, n = pts.shape
    det = det_fn(pts.reshape(-1, n)).reshape(B, S)
    rows = np.arange(B)
    i_max, i_min = np.argmax(det, axis=1), np.argmin(det, axis=1)
    cand = np.flatnonzero((det[rows, i_max] > 0) & (det[rows, i_min] < 0))
    if cand.size:
        both = np.concatenate([pts[cand, i_max[cand]], pts[cand, i_min[cand]]])
        signs = np.concatenate([point_det_sign(model, both[s : s + _POINT_CHUNK]) for s in range(0, len(both), _POINT_CHUNK)])
        k = cand.size
        out[cand] = (signs[:k] > 0) & (signs[k:] < 0)
    return out

