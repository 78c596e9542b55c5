"""``refine_map``: a finer map of the sub-box around a configuration, merged into the map.

The sub-box is ``[q - W, q + W]`` on the map's searched coordinates, intersected with its
search box; on the coordinates the map does not search (held, or the last joint, which
the map holds for all values) it spans the map's range, so those stay unsearched.  The
fine map is computed by ``compute_map`` with the map's robot and criterion and the given
epsilon, then merged by ``smap_core.maps.merge.merge_refinement`` (inside the sub-box the
fine boxes replace the coarse ones; coarse boxes crossing its faces are clipped to their
outside part; the pieces of proven singular boxes are proven again by the engine's
``probes.proven_singular``, ``prove_pieces``).  The two steps are also public
(``refine_request``, ``finish_refinement``) so that the explorer runs the computation in its
background process, streams its boxes (``compute_map``'s ``on_boxes``) and merges the result.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from smap_core.errors import SmapError


@dataclass(frozen=True)
class RefineRequest:
    """A validated refinement: the sub-box and the ``compute_map`` keywords that map it."""

    lower: np.ndarray
    """(n,) sub-box lower corner (the map's range on unsearched coordinates)."""
    upper: np.ndarray
    """(n,) sub-box upper corner."""
    around: np.ndarray
    """(n,) the configuration the sub-box is centred on (before clipping to the search box)."""
    half_width: float
    epsilon: float
    compute_kwargs: dict


def default_splits(lower: np.ndarray, upper: np.ndarray, searched: np.ndarray, epsilon: float) -> int:
    """Initial splits for the sub-box: one bisection per searched coordinate, at most 12.

    Enough tasks for the pool (``2^k / 16`` boxes each), never below the depth that the
    epsilon stop would reach anyway.
    """
    k = int(np.count_nonzero(searched))
    widths = (np.asarray(upper) - np.asarray(lower))[np.asarray(searched)]
    depth = int(sum(max(0, math.ceil(math.log2(w / epsilon))) for w in widths if w > 0))
    return int(max(0, min(k, depth, 12)))


def refine_request(smap: Any, around: Any, half_width: float, epsilon: float, *,
                   initial_splits: int | None = None, criterion: str | None = None, **compute_options: Any) -> RefineRequest:
    """Validate a refinement of ``smap`` around ``around`` (n,); ``SmapError`` (one line) on bad input."""
    if getattr(smap, "region", None) is not None:
        raise SmapError("the map was read for a region only: refine the whole map file")
    n = smap.n
    try:
        q = np.asarray(around, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise SmapError(f"around must be {n} numbers") from None
    if q.shape != (n,):
        raise SmapError(f"around needs {n} values (joints {', '.join(smap.joints)}), got {q.size}")
    if not np.all(np.isfinite(q)):
        raise SmapError("around contains NaN or infinite values")
    try:
        w = float(half_width)
        eps = float(epsilon)
    except (TypeError, ValueError):
        raise SmapError("half-width and epsilon must be numbers") from None
    if not (np.isfinite(w) and w > 0):
        raise SmapError(f"half-width must be a positive number of radians, got {half_width}")
    if not (np.isfinite(eps) and eps > 0):
        raise SmapError(f"epsilon must be a positive number of radians, got {epsilon}")
    if np.isfinite(smap.epsilon) and eps > smap.epsilon:
        raise SmapError(f"epsilon {eps:g} is larger than the map's epsilon {smap.epsilon:g}: a refinement must be finer")
    sub = np.asarray(smap.searched)
    slo, shi = smap.search_lower, smap.search_upper
    tol = 1e-12 * (1.0 + np.abs(slo) + np.abs(shi))
    outside = sub & ((q < slo - tol) | (q > shi + tol))
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        raise SmapError(f"around: {smap.joints[i]} = {q[i]:g} lies outside the map's search box "
                        f"[{slo[i]:g}, {shi[i]:g}]")
    lo, hi = slo.copy(), shi.copy()
    lo[sub] = np.maximum(q[sub] - w, slo[sub])
    hi[sub] = np.minimum(q[sub] + w, shi[sub])
    if not smap.robot or smap.criterion in ("", "synthetic"):
        raise SmapError("the map has no robot or criterion to recompute with (a synthetic map?)")
    from smap_core.robot.robot import load_robot

    robot = load_robot(smap.robot)
    if smap.robot_digest and robot.digest != smap.robot_digest:
        raise SmapError(f"robot {smap.robot!r} has changed since the map was computed (digest differs): "
                        "a refinement would mix two robots")
    splits = default_splits(lo, hi, sub, eps) if initial_splits is None else int(initial_splits)
    held_last = not bool(sub[-1])
    kwargs = {"robot": smap.robot, "lower": lo, "upper": hi, "epsilon": eps, "initial_splits": splits,
              "search_last": not held_last, "criterion": criterion or smap.criterion}
    if held_last:
        # compute_map holds the last joint and stores the robot's range; the map's range must match
        kwargs["lower"], kwargs["upper"] = lo.copy(), hi.copy()
        kwargs["lower"][-1], kwargs["upper"][-1] = robot.lower[-1], robot.upper[-1]
    kwargs.update(compute_options)
    if kwargs.get("task_size") is None:
        # one task per worker: each criterion call costs ~0.3 s however small its batch, and a
        # sub-box has few initial boxes (measured on spatial6.h5, W 0.05, epsilon 0.025, 1 worker:
        # 16 tasks of 2 boxes 22 s, 1 task of 32 boxes 6 s; the same 415 boxes)
        workers = kwargs.get("workers") or os.cpu_count() or 1
        kwargs["task_size"] = int(max(1, min(64, math.ceil(2 ** splits / int(workers)))))
    return RefineRequest(lower=lo, upper=hi, around=q, half_width=w, epsilon=eps, compute_kwargs=kwargs)


def prove_pieces(smap: Any, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """True where a box ``[lower, upper]`` (P, n) of ``smap`` provably contains a singular configuration.

    The search's proof (``probes.proven_singular``: opposite signs of ``det J*`` at two
    points of the box, each proven by interval arithmetic), on the box with the coordinates
    the map does not search held at the middle of their range, as the search holds them.
    Shape: (P,) bool.
    """
    import warnings

    from smap_core.engine import probes
    from smap_core.robot.robot import load_robot

    lower = np.array(lower, dtype=np.float64, ndmin=2)
    upper = np.array(upper, dtype=np.float64, ndmin=2)
    if not len(lower):
        return np.zeros(0, dtype=bool)
    robot = load_robot(smap.robot)
    held = ~np.asarray(smap.searched)
    mid = 0.5 * (np.asarray(smap.search_lower) + np.asarray(smap.search_upper))
    lower[:, held] = upper[:, held] = mid[held]
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        return probes.proven_singular(robot.model, lower, upper, robot.det_generalized_jacobian)


def finish_refinement(smap: Any, request: RefineRequest, fine: Any) -> Any:
    """Merge ``fine`` (the map ``request.compute_kwargs`` computed) into ``smap``; a new SMap.

    The clipped pieces of ``smap``'s proven singular boxes keep status 2 where
    ``prove_pieces`` proves them.
    """
    from smap_core.maps.merge import merge_refinement

    if not np.allclose(fine.search_lower[smap.searched], request.lower[smap.searched]) or \
            not np.allclose(fine.search_upper[smap.searched], request.upper[smap.searched]):
        raise SmapError("the refinement's search box is not the requested sub-box")
    return merge_refinement(smap, fine, request.lower, request.upper,
                            record={"around": [float(x) for x in request.around],
                                    "half_width": request.half_width},
                            prove=lambda lo, hi: prove_pieces(smap, lo, hi))


def refine_map(smap: Any, *, around: Any, half_width: float, epsilon: float, initial_splits: int | None = None,
               criterion: str | None = None, **compute_options: Any) -> Any:
    """A copy of ``smap`` with a finer map of the sub-box around ``around`` merged in.

    ``half_width`` W (rad): the sub-box is ``[q - W, q + W]`` on the searched coordinates,
    intersected with the search box; ``epsilon`` (rad, at most the map's): the fine map's
    stop width.  ``initial_splits`` (default ``default_splits``), ``criterion`` (default the
    map's) and the other keywords (``workers``, ``progress``, ``on_boxes``, ``prune``, ...)
    go to ``compute_map`` (``on_boxes`` sees the fine map's boxes as they are found, before
    the merge).  Every singular configuration enclosed by ``smap`` stays enclosed by
    the result (``smap_core.maps.merge``); its ``stats["refinements"]`` records this run.
    """
    from smap_core.engine.compute import compute_map

    request = refine_request(smap, around, half_width, epsilon, initial_splits=initial_splits,
                             criterion=criterion, **compute_options)
    fine = compute_map(**request.compute_kwargs)
    return finish_refinement(smap, request, fine)
