"""Box minus box, and the merge of a finer map of a sub-box into a map (``smap refine``).

The merge keeps the map's guarantee: every singular configuration of the search box lies in
a box of the merged map.  Inside the sub-box ``S`` the fine map's boxes replace the coarse
ones (the fine search certified everything else in ``S`` regular, on closed boxes); a coarse
box ``B`` that crosses a face of ``S`` is replaced by ``B \\ S``, cut into at most ``2k`` boxes
(``k`` searched coordinates), which cover the part of ``B`` outside ``S``; coarse boxes
outside ``S`` are kept as they are.

Statuses of clipped pieces: a *proven singular* box (2) is proven to contain a singular
configuration, which may lie in the part now cut away, so its pieces drop to undecided (0)
unless they are proven again: ``merge_refinement``'s ``prove`` (the engine passes its proof
of singularity, ``smap_core.engine.refine.finish_refinement``) restores status 2 on each
piece it proves.  A *heuristic* box (1) stays heuristic (no certificate was tried on it;
cutting it makes no claim), an undecided one (0) stays undecided.  Provenance of each refinement is kept in the map's
stats as the JSON list ``stats["refinements"]`` (docs/map-format.md).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from smap_core.errors import SmapError

UNDECIDED, HEURISTIC, PROVEN = 0, 1, 2
REFINEMENTS_KEY = "refinements"


def box_minus_box(lower: np.ndarray, upper: np.ndarray, cut_lower: np.ndarray, cut_upper: np.ndarray,
                  axes: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The part of boxes ``[lower, upper]`` (M, n) outside the box ``[cut_lower, cut_upper]`` (n,).

    Returns ``(lower, upper, source, clipped)``: pieces (P, n) and, per piece, the row of
    the box it comes from (P,) and whether it is a cut piece rather than a whole box (P,).  For each box meeting the cut's interior, axis ``i`` of ``axes`` (all
    coordinates by default; the others must lie inside the cut) gives at most two pieces:
    below and above the cut on axis ``i``, restricted to the cut's range on the axes before
    ``i``.  The pieces of a box are disjoint but for shared faces, and with the cut they
    cover the box: ``B = (B & S) | pieces``, volumes adding up.  A box touching the cut only
    on a face is returned whole; a box inside the cut gives no piece.  Vectorized over boxes
    (one pass per axis and side).
    """
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    cut_lower = np.asarray(cut_lower, dtype=np.float64).reshape(-1)
    cut_upper = np.asarray(cut_upper, dtype=np.float64).reshape(-1)
    n = lower.shape[1]
    if cut_lower.shape != (n,) or cut_upper.shape != (n,):
        raise SmapError(f"the cut box must have shape ({n},), got {cut_lower.shape} and {cut_upper.shape}")
    if axes is None:
        axes = np.arange(n)
    else:
        axes = np.asarray(axes)
        axes = np.flatnonzero(axes) if axes.dtype == bool else axes.astype(np.int64)
    # boxes whose interior meets the cut's (on the cut axes): these are cut, the others kept whole
    meets = np.all((lower[:, axes] < cut_upper[axes]) & (upper[:, axes] > cut_lower[axes]), axis=1)
    keep = np.flatnonzero(~meets)
    cut = np.flatnonzero(meets)
    out_l, out_u, out_s = [lower[keep]], [upper[keep]], [keep]
    lo, hi = lower[cut].copy(), upper[cut].copy()  # the rest, shrunk onto the cut axis by axis
    for i in axes:
        below = lo[:, i] < cut_lower[i]
        if below.any():
            pl, pu = lo[below].copy(), hi[below].copy()
            pu[:, i] = cut_lower[i]
            out_l.append(pl), out_u.append(pu), out_s.append(cut[below])
        above = hi[:, i] > cut_upper[i]
        if above.any():
            pl, pu = lo[above].copy(), hi[above].copy()
            pl[:, i] = cut_upper[i]
            out_l.append(pl), out_u.append(pu), out_s.append(cut[above])
        lo[:, i] = np.maximum(lo[:, i], cut_lower[i])
        hi[:, i] = np.minimum(hi[:, i], cut_upper[i])
    source = np.concatenate(out_s).astype(np.int64)
    clipped = np.ones(len(source), dtype=bool)
    clipped[: len(keep)] = False
    return np.concatenate(out_l), np.concatenate(out_u), source, clipped


def refinements(smap: Any) -> list[dict]:
    """The refinements recorded in a map's stats (oldest first); [] for an unrefined map."""
    raw = smap.stats.get(REFINEMENTS_KEY)
    if raw is None:
        return []
    try:
        value = json.loads(raw if isinstance(raw, str) else bytes(raw).decode())
    except (TypeError, ValueError):
        return []
    return value if isinstance(value, list) else []


def merge_refinement(coarse: Any, fine: Any, sub_lower: np.ndarray, sub_upper: np.ndarray, *,
                     record: dict | None = None,
                     prove: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None, robot: Any = None) -> Any:
    """``coarse`` with the boxes of ``fine`` (a map of the sub-box) in place of its own there.

    ``sub_lower, sub_upper`` (n,): the sub-box ``fine`` was computed over (inside
    ``coarse``'s search box, full range on the coordinates ``coarse`` does not search).
    Both maps must share robot digest (or, with ``robot``, both name it:
    ``Robot.matches_digest``), coordinates and searched mask.  Returns a new
    ``SMap`` with ``coarse``'s provenance plus one entry in ``stats["refinements"]``: the
    sub-box, the fine map's epsilon, criterion, initial splits, seconds, box count, creation
    time, and ``record``'s extra keys.

    ``prove(lower, upper)`` (P, n) -> (P,) bool, if given, is called once on the clipped
    pieces of the proven boxes: where it is True (the piece provably contains a singular
    configuration) the piece keeps status 2, elsewhere it drops to 0.
    """
    from smap_core.maps.smap import SMap

    sub_lower = np.asarray(sub_lower, dtype=np.float64).reshape(-1)
    sub_upper = np.asarray(sub_upper, dtype=np.float64).reshape(-1)
    n = coarse.n
    if fine.n != n or tuple(fine.joints) != tuple(coarse.joints):
        raise SmapError("the refinement's coordinates differ from the map's")
    same = (lambda a, b: robot.matches_digest(a) and robot.matches_digest(b)) if robot is not None else (lambda a, b: a == b)
    if coarse.robot_digest and fine.robot_digest and not same(coarse.robot_digest, fine.robot_digest):
        raise SmapError("the refinement was computed for another robot (digest differs)")
    if not np.array_equal(fine.searched, coarse.searched):
        raise SmapError("the refinement searches other coordinates than the map")
    if fine.singularity != coarse.singularity:
        raise SmapError(f"the refinement encloses another singular set ({fine.singularity!r}) than the map "
                        f"({coarse.singularity!r})")
    if sub_lower.shape != (n,) or sub_upper.shape != (n,) or np.any(sub_lower > sub_upper):
        raise SmapError(f"the sub-box must have shape ({n},) with lower <= upper")
    sub = coarse.searched
    if np.any(sub_lower[sub] < coarse.search_lower[sub]) or np.any(sub_upper[sub] > coarse.search_upper[sub]):
        raise SmapError("the sub-box leaves the map's search box")
    if np.any(sub_lower[~sub] > coarse.search_lower[~sub]) or np.any(sub_upper[~sub] < coarse.search_upper[~sub]):
        raise SmapError("the sub-box must span the map's range on the coordinates the map does not search")
    lo, hi, src, clipped = box_minus_box(coarse.lower, coarse.upper, sub_lower, sub_upper, axes=sub)
    status = coarse.status[src].copy()
    dropped = np.flatnonzero(clipped & (status == PROVEN))
    status[dropped] = UNDECIDED  # a piece of a proven box may miss the proven point
    reproven = 0
    if prove is not None and dropped.size:
        ok = np.asarray(prove(lo[dropped], hi[dropped]), dtype=bool).reshape(-1)
        if ok.shape != dropped.shape:
            raise SmapError(f"prove must return one flag per piece ({dropped.size}), got {ok.shape}")
        status[dropped[ok]] = PROVEN
        reproven = int(ok.sum())
    entry = {
        "lower": [float(x) for x in sub_lower],
        "upper": [float(x) for x in sub_upper],
        "epsilon": float(fine.epsilon),
        "criterion": str(fine.criterion),
        "initial_splits": int(fine.initial_splits),
        "seconds": float(fine.stats.get("seconds", float("nan"))),
        "boxes": len(fine),
        "coarse_boxes_removed": int(len(coarse) - np.count_nonzero(~clipped)),
        "pieces": int(np.count_nonzero(clipped)),
        "pieces_of_proven": int(dropped.size),
        "pieces_reproven": reproven,
        "created": str(fine.created),
        "software_version": str(fine.software_version),
    }
    entry.update(record or {})
    stats = dict(coarse.provenance.stats)
    stats[REFINEMENTS_KEY] = json.dumps(refinements(coarse) + [entry])
    fl = np.asarray(fine.lower, dtype=np.float64)
    fu = np.asarray(fine.upper, dtype=np.float64)
    return SMap(np.concatenate([lo, fl]), np.concatenate([hi, fu]),
                np.concatenate([status, np.asarray(fine.status, dtype=np.uint8)]),
                joints=coarse.joints, search_lower=coarse.search_lower, search_upper=coarse.search_upper,
                searched=coarse.searched, provenance=replace(coarse.provenance, stats=stats))


def describe_refinements(smap: Any) -> list[str]:
    """Lines for ``smap info``: one per refinement, oldest first."""
    lines = []
    for k, r in enumerate(refinements(smap)):
        lo, hi = np.asarray(r.get("lower", [])), np.asarray(r.get("upper", []))
        sub = np.asarray(smap.searched) if len(lo) == smap.n else np.ones(len(lo), dtype=bool)
        box = ", ".join(f"{smap.joints[i]} [{lo[i]:.4f}, {hi[i]:.4f}]" for i in np.flatnonzero(sub)) if len(lo) == smap.n else "?"
        lines.append(f"refined {k + 1}   epsilon {float(r.get('epsilon', float('nan'))):g} rad, criterion {r.get('criterion', '?')}, "
                     f"{r.get('boxes', '?')} boxes in {float(r.get('seconds', float('nan'))):.3g} s, {r.get('created', '?')}")
        lines.append(f"            over {box}")
    return lines
