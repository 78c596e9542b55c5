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
background process, streams its boxes (``compute_map``'s ``on_boxes``) and merges the result::

    request = refine_request(smap, q, 0.05, 0.01, backend="pool:2")
    merged = refine_map(smap, request, progress=print)
    # or, in two steps: fine = compute_map(request.map, backend=request.backend); finish_refinement(smap, request, fine)
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from smap_core.engine.backend import Backend
from smap_core.engine.request import MapRequest
from smap_core.errors import SmapError


@dataclass(frozen=True)
class RefineRequest:
    """A validated refinement: the sub-box and the ``MapRequest`` of its fine map."""

    lower: np.ndarray
    """(n,) sub-box lower corner (the map's range on unsearched coordinates)."""
    upper: np.ndarray
    """(n,) sub-box upper corner."""
    around: np.ndarray
    """(n,) the configuration the sub-box is centred on (before clipping to the search box)."""
    half_width: float
    epsilon: float
    map: MapRequest
    """The fine map's request: the map's robot and criterion, the sub-box, ``epsilon``."""
    backend: Backend = field(default_factory=Backend)
    """Where the refinement was planned to run (its default task size is one task per
    worker); ``refine_map`` runs on it unless given another."""

    @property
    def compute_kwargs(self) -> dict:
        """Deprecated: ``compute_map``'s keywords of earlier releases for this refinement;
        use ``compute_map(request.map, backend=request.backend)``."""
        warnings.warn("RefineRequest.compute_kwargs is deprecated: call compute_map(request.map, backend=request.backend)",
                      DeprecationWarning, stacklevel=2)
        m = self.map
        kwargs = {"robot": m.robot, "lower": np.array(m.lower), "upper": np.array(m.upper), "epsilon": m.epsilon,
                  "initial_splits": m.initial_splits, "search_last": m.search_last, "criterion": m.criterion,
                  "task_size": m.task_size}
        defaults = MapRequest(robot=m.robot, epsilon=m.epsilon, initial_splits=m.initial_splits)
        for name in ("prepass", "prune", "unit_budget", "attempt_width", "batch_size"):
            if getattr(m, name) != getattr(defaults, name):
                kwargs[name] = getattr(m, name)
        b = self.backend
        if b.kind == "process":
            kwargs["workers"] = 1
        elif b.kind == "pool" and b.workers is not None:
            kwargs["workers"] = b.workers
        elif b.kind == "dask":
            kwargs["scheduler" if b.address else "dask_local"] = b.address or b.workers
        return kwargs


def _slots(backend: Backend) -> int:
    """Workers ``backend`` runs (a scheduler's are not known before connecting: one per local core)."""
    b = backend.resolved()
    if b.kind == "process":
        return 1
    return int(b.workers or os.cpu_count() or 1)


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
                   initial_splits: int | None = None, criterion: str | None = None, backend: Backend | str | None = None,
                   workers: int | None = None, **options: Any) -> RefineRequest:
    """Validate a refinement of ``smap`` around ``around`` (n,); ``SmapError`` (one line) on bad input.

    ``initial_splits`` default ``default_splits``; ``criterion`` default the map's;
    ``backend`` where it is to run (default a pool of all cores; ``workers``: the former
    spelling, ``workers=1`` this process); ``options``: other ``MapRequest`` fields of the
    fine map (``task_size``, default one task per worker; ``unit_budget``, ``prune``, ...).
    """
    if workers is not None:
        if backend is not None:
            raise TypeError("refine_request(): give backend= or workers=, not both")
        backend = Backend.from_options(workers=workers)
    backend = Backend.of(backend)
    unknown = sorted(set(options) - {f.name for f in fields(MapRequest)} - {"robot", "lower", "upper", "epsilon", "scenario"})
    if unknown or set(options) & {"robot", "lower", "upper", "epsilon", "scenario"}:
        raise TypeError(f"refine_request() got an unexpected keyword argument {(unknown or sorted(options))[0]!r}")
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
    if smap.robot_digest and not robot.matches_digest(smap.robot_digest):
        raise SmapError(f"robot {smap.robot!r} has changed since the map was computed (digest differs): "
                        "a refinement would mix two robots")
    splits = default_splits(lo, hi, sub, eps) if initial_splits is None else int(initial_splits)
    held_last = not bool(sub[-1])
    req_lo, req_hi = lo.copy(), hi.copy()
    if held_last:
        # the search holds the last joint and stores the robot's range; the map's range must match
        req_lo[-1], req_hi[-1] = robot.lower[-1], robot.upper[-1]
    if options.get("task_size") is None:
        # one task per worker: each criterion call costs ~0.3 s however small its batch, and a
        # sub-box has few initial boxes (measured on spatial6.h5, W 0.05, epsilon 0.025, 1 worker:
        # 16 tasks of 2 boxes 22 s, 1 task of 32 boxes 6 s; the same 415 boxes)
        options["task_size"] = int(max(1, min(64, math.ceil(2 ** splits / _slots(backend)))))
    fine = MapRequest(robot=smap.robot, lower=req_lo, upper=req_hi, epsilon=eps, initial_splits=splits,
                      search_last=not held_last, criterion=criterion or smap.criterion,
                      **{k: v for k, v in options.items() if v is not None})
    return RefineRequest(lower=lo, upper=hi, around=q, half_width=w, epsilon=eps, map=fine, backend=backend)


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
    """Merge ``fine`` (the map of ``request.map``) into ``smap``; a new SMap.

    The clipped pieces of ``smap``'s proven singular boxes keep status 2 where
    ``prove_pieces`` proves them.
    """
    from smap_core.maps.merge import merge_refinement

    if not np.allclose(fine.search_lower[smap.searched], request.lower[smap.searched]) or \
            not np.allclose(fine.search_upper[smap.searched], request.upper[smap.searched]):
        raise SmapError("the refinement's search box is not the requested sub-box")
    from smap_core.robot.robot import load_robot  # the kernels' layer, loaded where a refinement is merged

    return merge_refinement(smap, fine, request.lower, request.upper,
                            record={"around": [float(x) for x in request.around],
                                    "half_width": request.half_width},
                            prove=lambda lo, hi: prove_pieces(smap, lo, hi), robot=load_robot(smap.robot))


_RUN_OPTIONS = ("checkpoint", "checkpoint_every", "resume", "progress", "on_boxes", "max_boxes", "progress_interval")


def refine_map(smap: Any, request: RefineRequest | None = None, *, backend: Backend | str | None = None,
               progress: Callable | None = None, on_boxes: Callable | None = None, **keywords: Any) -> Any:
    """A copy of ``smap`` with a finer map of ``request``'s sub-box merged in (``refine_request``).

    The fine map runs on ``backend`` (default: the request's); ``progress`` and ``on_boxes``
    go to ``compute_map`` (``on_boxes`` sees the fine map's boxes as they are found, before
    the merge), as do ``compute_map``'s other run options (``checkpoint``, ...). Every
    singular configuration enclosed by ``smap`` stays enclosed by the result
    (``smap_core.maps.merge``); its ``stats["refinements"]`` records this run.

    Deprecated: ``refine_map(smap, around=q, half_width=W, epsilon=E, workers=..., ...)``
    (``refine_request``'s arguments as keywords) still works for one release, with a
    ``DeprecationWarning``.
    """
    from smap_core.engine.compute import compute_map

    run = {k: keywords.pop(k) for k in _RUN_OPTIONS if k in keywords}
    if request is None or keywords:
        if request is not None:
            raise TypeError(f"refine_map(smap, request, ...): {sorted(keywords)[0]} belongs to refine_request")
        warnings.warn("refine_map(smap, around=..., half_width=..., epsilon=...) is deprecated: "
                      "call refine_map(smap, refine_request(smap, around, half_width, epsilon), backend=...)",
                      DeprecationWarning, stacklevel=2)
        missing = [k for k in ("around", "half_width", "epsilon") if k not in keywords]
        if missing:
            raise TypeError(f"refine_map() missing keyword argument {missing[0]!r}")
        request = refine_request(smap, keywords.pop("around"), keywords.pop("half_width"), keywords.pop("epsilon"),
                                 backend=backend, **keywords)
    fine = compute_map(request.map, backend=request.backend if backend is None else backend, progress=progress,
                       on_boxes=on_boxes, **run)
    return finish_refinement(smap, request, fine)
