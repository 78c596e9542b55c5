"""``compute_map``: run the branch and bound of a ``MapRequest`` on a ``Backend``; an ``SMap``.

``compute_map(MapRequest.from_scenario("spatial6"), backend="pool:2")``. The request
(``smap_core.engine.request``) says what is computed; the backend
(``smap_core.engine.backend``) where. The work is split into fixed tasks
(``smap_core.engine.search``: a contiguous range of initial boxes each, fixed by the request,
never by the workers), searched in work units of at most ``unit_budget`` evaluated boxes
whose open frontier becomes new units, by the one driver ``schedule.drive``; a task's
leaves are merged in one canonical order (``search.merge_leaves``) and tasks are put back
in task order, so the map is the same for any unit budget, any number of workers and any
backend.

Around the search:

* pruning (paper III-D, ``smap_core.engine.pruning``): a point cloud computed once, before the
  tasks, stored in the problem (every worker gets it) and in the map;
* checkpoints (``smap_core.engine.checkpoint``): finished tasks and finished units (with the
  open frontier) stream to a folder beside the output, a resumed run reopens the frontier
  and ends with the very same map; its identity is the prepared request's;
* faults: a crashed worker process breaks the pool; it is replaced and the unfinished
  units are submitted again (``backend.PoolBackend``).

The keyword call of earlier releases (``compute_map("spatial6", epsilon=..., workers=2)``)
still works, with a ``DeprecationWarning`` naming the new call.
"""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from smap_core.engine.backend import Backend, open_backend
from smap_core.engine.request import (  # noqa: F401 - re-exported: the names of earlier releases
    BATCH_SIZE, MAX_TASK_SIZE, TASKS_TARGET, UNIT_BUDGET, MapFrame, MapRequest, PreparedRequest, PruneOptions, engine_digest, identity,
)
from smap_core.engine.search import SearchProblem, TaskResult, _volume
from smap_core.errors import SmapError

CERTIFIED_FOR = ("the robot model's float64 parameters on the machine that computed the map (robot_digest: their description to 10 decimals) and the float64 constants the engine derives from them (mass sums, 1/m); "
                 "docs/conventions.md, 'What is certified'")
"""A map's ``certified_for`` provenance: what exactly its proof is about."""
PROGRESS_INTERVAL_S = 5.0


@dataclass
class Progress:
    """What a progress callback receives after each finished task."""

    tasks_done: int
    tasks_total: int
    boxes_evaluated: int
    boxes_stored: int
    certified_fraction: float
    """Volume proven regular so far, as a fraction of the searched volume."""
    elapsed: float
    boxes_open: int = 0
    """Boxes of the open frontier (work units not yet searched or in flight)."""
    units_done: int = 0
    estimated_total: float | None = None
    """The engine's estimate of the boxes the whole run evaluates (``schedule.estimate_boxes``)."""
    remaining_seconds: float | None = None
    """Rough time left: the estimated boxes not yet evaluated (at least the open ones) at the run's rate."""


@dataclass(frozen=True)
class StoredBoxes:
    """Boxes a run has stored, as ``compute_map``'s ``on_boxes`` receives them when a result arrives.

    A work unit's stored leaves are final as a region (the search never revisits them) but
    not yet in their map form: sibling leaves still merge into their parent, and statuses
    are those before the proofs of singularity (0 or 1).  When the task ends, its boxes as
    the map stores them (merged, proven) come with ``final`` set: they replace the task's
    earlier leaves, so the final batches of all tasks, in task order, are the map's boxes.
    """

    task: int
    lower: np.ndarray
    """Shape: (B, n), in the map's frame (an unsearched last joint spans its range)."""
    upper: np.ndarray
    """Shape: (B, n)."""
    status: np.ndarray
    """Shape: (B,) uint8, the map's statuses (final batches) or the leaves' (0 or 1)."""
    final: bool
    """True: the task's boxes in the map, replacing its earlier leaves; False: one unit's leaves."""



def make_cloud(problem: SearchProblem, prune: PruneOptions) -> tuple[np.ndarray, float, dict]:
    """The pruning cloud and volume threshold of ``problem``; returns (cloud, volume, stats)."""
    from smap_core.engine.pruning import CloudOptions, point_cloud
    from smap_core.robot.robot import load_robot

    opts = CloudOptions(starts=prune.starts, keep=prune.keep, iterations=prune.iterations, seed=prune.seed)
    res = point_cloud(load_robot(problem.robot), problem.lower, problem.upper, opts)
    return res.points, prune_volume(problem, prune), {"cloud_points": len(res.points), "cloud_seconds": res.seconds, "cloud_threshold": res.threshold}


def prune_volume(problem: SearchProblem, prune: PruneOptions) -> float:
    """The volume threshold: explicit, or that of boxes ``prune.levels`` bisections above epsilon."""
    from smap_core.engine.pruning import prune_volume_for_levels

    if prune.volume is not None:
        return float(prune.volume)
    return prune_volume_for_levels(problem.lower, problem.upper, problem.searched, problem.epsilon, prune.levels)


_REQUEST_KEYWORDS = ("robot", "lower", "upper", "epsilon", "initial_splits", "search_last", "criterion", "batch_size",
                     "prepass", "prune", "task_size", "unit_budget", "attempt_width")
_BACKEND_KEYWORDS = ("workers", "scheduler", "dask_local")


def compute_map(
    request: MapRequest | str | None = None,
    *,
    backend: Backend | str | None = None,
    checkpoint: str | os.PathLike | None = None,
    checkpoint_every: float = 60.0,
    resume: bool = False,
    progress: Callable[[Progress], None] | None = None,
    on_boxes: Callable[[StoredBoxes], None] | None = None,
    max_boxes: float | None = None,
    progress_interval: float = PROGRESS_INTERVAL_S,
    **keywords: Any,
):
    """Compute the certified S-Map of ``request``. Returns an ``SMap`` (not yet saved; ``SMap.save``).

    ``request``: a ``MapRequest`` (``MapRequest.from_scenario("spatial6", epsilon=0.02)``).
    ``backend``: where it runs, a ``Backend`` or its string (``"process"``, ``"pool:4"``,
    ``"dask:2"``, ``"tcp://HOST:PORT"``); default a pool of all cores. The map is the same,
    box for box, on every backend. ``SmapError`` (one line) on bad input, e.g. a criterion
    that does not fit the robot.

    Run options: ``checkpoint`` (a folder, e.g. ``checkpoint.default_path(out)``) written
    every ``checkpoint_every`` seconds, and ``resume`` to continue from it (refused if it is
    of another computation; an existing checkpoint is never overwritten without ``resume``:
    delete it first); ``max_boxes`` (refuse, before anything is written, a run whose
    estimated boxes evaluated pass it: the CLI passes ``schedule.MAX_BOXES`` unless
    ``--force``); ``progress`` is called at least every ``progress_interval`` seconds;
    ``on_boxes`` (in this process, as each work unit's and each task's result arrives)
    receives the boxes stored so far as ``StoredBoxes`` (the tasks and units of a resumed
    run's checkpoint are not sent again).

    Deprecated: the keyword call ``compute_map(scenario, epsilon=..., workers=...,
    scheduler=..., dask_local=..., ...)`` (the request's fields and the three spellings of
    the backend as keywords) still works for one release, with a ``DeprecationWarning``.
    """
    if "scenario" in keywords:  # the keyword spelling of the earlier ``compute_map(scenario=...)``
        if request is not None:
            raise TypeError("compute_map(): give the request or scenario=, not both")
        request = keywords.pop("scenario")
        if request is None and not keywords:
            raise SmapError("give a scenario or a robot (with --lower/--upper/--epsilon/--splits)")
    if not isinstance(request, MapRequest) or keywords:
        request, backend = _from_keywords(request, backend, keywords)
    return _compute(request.prepare(), Backend.of(backend), checkpoint=checkpoint, checkpoint_every=checkpoint_every,
                    resume=resume, progress=progress, on_boxes=on_boxes, max_boxes=max_boxes, progress_interval=progress_interval)


def _from_keywords(scenario: Any, backend: Any, keywords: dict) -> tuple[MapRequest, Backend | str | None]:
    """The request and backend of the deprecated keyword call (with its warning)."""
    unknown = sorted(set(keywords) - set(_REQUEST_KEYWORDS) - set(_BACKEND_KEYWORDS))
    if unknown:
        raise TypeError(f"compute_map() got an unexpected keyword argument {unknown[0]!r}")
    if isinstance(scenario, MapRequest):
        raise TypeError(f"compute_map(request, ...): {sorted(keywords)[0]} is a field of the request or of the backend, "
                        "not a keyword: request.replace(...) or backend=...")
    if scenario is not None and not isinstance(scenario, (str, os.PathLike)):
        raise TypeError(f"compute_map() takes a MapRequest, got {type(scenario).__name__}")
    warnings.warn("compute_map(scenario, epsilon=..., workers=...) is deprecated: "
                  "call compute_map(MapRequest.from_scenario(scenario, epsilon=...), backend='pool:N')", DeprecationWarning, stacklevel=3)
    spelled = {k: keywords.pop(k) for k in _BACKEND_KEYWORDS if k in keywords}
    if spelled and backend is not None:
        raise TypeError("compute_map(): give backend= or workers/scheduler/dask_local, not both")
    if spelled:
        backend = Backend.from_options(**spelled)
    return request_of(None if scenario is None else str(scenario), **keywords), backend


def request_of(scenario: str | None = None, **options: Any) -> MapRequest:
    """The request of a scenario and/or explicit options, ``None`` meaning "not given" (as the
    CLI's options and the keyword call of earlier releases give them)."""
    options = {k: v for k, v in options.items() if v is not None}
    if options.get("prune") is False:
        del options["prune"]
    if scenario is not None:
        return MapRequest.from_scenario(scenario, **options)
    if options.get("robot") is None:
        raise SmapError("give a scenario or a robot (with --lower/--upper/--epsilon/--splits)")
    if options.get("epsilon") is None or options.get("initial_splits") is None:
        raise SmapError("epsilon and the number of initial splits are required without a scenario")
    return MapRequest(**options)


def build_problem(scenario: str | None = None, **options: Any) -> tuple[SearchProblem, dict]:
    """Deprecated: ``request_of(scenario, **options).prepare()`` gives the problem and the typed ``MapFrame``.

    Returns ``(problem, frame)`` with the frame as the dict of earlier releases
    (``robot``, ``search_lower``, ``search_upper``, ``searched``, ``search_last``).
    """
    warnings.warn("build_problem(...) is deprecated: use MapRequest.from_scenario(...).prepare() "
                  "(.problem, .frame)", DeprecationWarning, stacklevel=2)
    prepared = request_of(scenario, **options).prepare()
    f = prepared.frame
    return prepared.problem, {"robot": f.robot, "search_lower": f.search_lower, "search_upper": f.search_upper,
                              "searched": f.searched, "search_last": f.search_last}


def _compute(prepared: PreparedRequest, backend: Backend, *, checkpoint, checkpoint_every: float, resume: bool,
             progress, on_boxes, max_boxes, progress_interval: float):
    from smap_core.engine.checkpoint import Checkpoint
    from smap_core.engine.schedule import Frontier, drive, estimate_boxes

    request, problem, frame = prepared.request, prepared.problem, prepared.frame
    scenario = request.scenario or None
    estimate = estimate_boxes(problem)
    if max_boxes is not None and estimate["boxes"] > max_boxes:
        raise SmapError(f"epsilon {problem.epsilon:g} would need about {estimate['boxes']:.2g} boxes evaluated (engine estimate: {100 * estimate['sign_fraction']:.1f}% of {estimate['cells']:.2g} finest cells change sign), over {max_boxes:.0e}: pass --force to run it anyway")
    ident = prepared.identity()
    t0 = time.perf_counter()
    extra: dict[str, Any] = {}
    ck = None
    cloud = None
    if checkpoint is not None:
        ck_path = Path(checkpoint)
        if backend.kind == "dask" and backend.address is not None:
            from smap_core.engine.distributed import CONNECT_TIMEOUT_S, _probe

            _probe(backend.address, CONNECT_TIMEOUT_S)  # before anything is written
        if (ck_path / "problem.h5").is_file() and (resume or any(ck_path.glob("part-*.h5"))):
            if not resume:
                raise SmapError(f"a checkpoint of an unfinished run exists at {ck_path}: pass --resume to continue it, or delete it")
            ck = Checkpoint.open(ck_path, ident, every=checkpoint_every)
            cloud = ck.cloud
            extra["resumed_tasks"] = len(ck.completed)
    if request.prune is not None:
        if ck is None:
            cloud, volume, cstats = make_cloud(problem, request.prune)
            extra.update(cstats)
        else:
            volume = prune_volume(problem, request.prune)
        problem = replace(problem, cloud=cloud, prune_volume=volume)
        extra["prune_volume"] = volume
    if checkpoint is not None and ck is None:
        ck = Checkpoint.create(checkpoint, ident, cloud, every=checkpoint_every)
    done = set(ck.completed) if ck is not None else set()
    tasks = [t for t in range(problem.n_tasks) if t not in done]
    memory = _MemoryStore()
    sink = ck.add if ck is not None else memory.add
    restored = ck.open_units if ck is not None else {}
    extra["resumed_units"] = sum(len(v) for v in restored.values())
    frontier = Frontier(problem, tasks, restored)
    runner = open_backend(backend, problem)
    total_volume = float(_volume(problem.lower, problem.upper, problem.searched))
    state = {"tasks": len(done), "stored": ck.rows if ck is not None else 0, "evaluated": 0, "regular": 0.0}
    if ck is not None:
        for seg in ck.iter_segments(boxes=False):
            state["evaluated"] += int(seg["evaluated"].sum())
            state["regular"] += float(seg["regular_volume"].sum())
        for units in restored.values():
            state["evaluated"] += sum(int(u.evaluated.sum()) for u in units)
            state["regular"] += sum(u.regular_volume for u in units)
    prior_eval, prior_tasks = state["evaluated"], state["tasks"]

    def send_boxes(res: TaskResult | Any, final: bool) -> None:
        if on_boxes is None or not len(res.status):
            return
        lo, hi = res.lower, res.upper
        if not frame.search_last:  # as assemble_segments stores them: the held last joint spans its range
            lo, hi = lo.copy(), hi.copy()
            lo[:, -1], hi[:, -1] = frame.search_lower[-1], frame.search_upper[-1]
        on_boxes(StoredBoxes(int(res.task), lo, hi, np.asarray(res.status, dtype=np.uint8), final))

    def on_task(res: TaskResult) -> None:
        sink(res)
        state["tasks"] += 1
        state["stored"] += len(res.status)
        send_boxes(res, True)

    def tick() -> None:
        if ck is not None:
            ck.maybe_flush()
        if progress is None:
            return
        evaluated = state["evaluated"] + frontier.evaluated
        elapsed = time.perf_counter() - t0
        rate = (evaluated - prior_eval) / elapsed if elapsed > 0 else 0.0
        left = max(estimate["boxes"] - evaluated, frontier.open_boxes)
        seconds_left = left / rate if rate > 0 else None
        done = state["tasks"] - prior_tasks
        if done > 0 and seconds_left is not None:
            # the estimate undercounts where the criterion fails far from the singular set
            # (spatial6-full): the tasks finished so far give a second, independent figure
            seconds_left = max(seconds_left, elapsed * (problem.n_tasks - state["tasks"]) / done)
        progress(Progress(
            state["tasks"], problem.n_tasks, evaluated, state["stored"] + frontier.leaves,
            (state["regular"] + frontier.regular) / total_volume, elapsed,
            boxes_open=frontier.open_boxes, units_done=frontier.units_done, estimated_total=estimate["boxes"],
            remaining_seconds=seconds_left,
        ))

    store_unit = ck.add_unit if ck is not None else (lambda res: None)

    def on_unit(res: Any) -> None:
        store_unit(res)
        send_boxes(res, False)
    ok = False
    try:
        drive(frontier, runner, on_unit=on_unit, on_task=on_task, tick=tick, interval=progress_interval)
        ok = True
    finally:
        runner.close(ok)
        if ck is not None:
            ck.flush()
    extra["units"] = frontier.units_done
    extra["estimated_boxes"] = float(estimate["boxes"])
    if ck is not None:
        extra["checkpoint_flushes"] = ck.flushes
        extra["checkpoint_seconds"] = ck.flush_seconds
    seconds = time.perf_counter() - t0
    parts = ck.iter_segments if ck is not None else memory.segments
    try:
        return assemble_segments(problem, frame, parts, seconds=seconds, workers=runner.slots, scenario=scenario, extra=extra,
                                 request=request, engine_digest=ident["engine_digest"])
    finally:
        runner.join()  # the pool's workers exited while the map was assembled


def search_tasks(problem: SearchProblem, tasks: Iterable[int], *, backend: Backend | str | None = "process") -> list[TaskResult]:
    """The ``TaskResult`` of each of ``tasks``, in task order, searched on ``backend`` by the
    run's own driver (no checkpoint; for benchmarks and tests of a part of a problem)."""
    from smap_core.engine.schedule import Frontier, drive

    tasks = list(tasks)
    out: dict[int, TaskResult] = {}
    if not tasks:
        return []
    runner = open_backend(Backend.of(backend), problem)
    ok = False
    try:
        drive(Frontier(problem, tasks), runner, on_unit=lambda res: None, on_task=lambda res: out.setdefault(res.task, res), tick=lambda: None)
        ok = True
    finally:
        runner.close(ok)
        runner.join()
    return [out[t] for t in sorted(out)]


class _MemoryStore:
    """Task results kept in memory (no checkpoint), returned as one segment."""

    def __init__(self) -> None:
        self.results: dict[int, TaskResult] = {}

    def add(self, res: TaskResult) -> None:
        self.results.setdefault(res.task, res)

    def segments(self, boxes: bool = True) -> Iterator[dict]:
        if self.results:
            yield _segment_of([self.results[t] for t in sorted(self.results)], boxes)


def _segment_of(parts: list[TaskResult], boxes: bool = True) -> dict:
    levels = max(len(p.evaluated) for p in parts)
    ev = np.zeros((len(parts), levels), dtype=np.int64)
    for i, p in enumerate(parts):
        ev[i, : len(p.evaluated)] = p.evaluated
    seg = {
        "tasks": np.array([p.task for p in parts], dtype=np.int64),
        "rows": np.array([len(p.status) for p in parts], dtype=np.int64),
        "evaluated": ev,
        "regular_volume": np.array([p.regular_volume for p in parts]),
        "volume": np.array([p.volume for p in parts]),
    }
    if boxes:
        seg["lower"] = np.concatenate([p.lower for p in parts])
        seg["upper"] = np.concatenate([p.upper for p in parts])
        seg["status"] = np.concatenate([p.status for p in parts]).astype(np.uint8)
    return seg



def assemble_segments(problem: SearchProblem, frame: MapFrame, segments: Callable[..., Iterable[dict]], *, seconds: float, workers: int, scenario: str | None, extra: dict | None = None,
                      request: MapRequest | None = None, engine_digest: str = ""):
    """Build the ``SMap`` from result segments (checkpoint files or memory), in task order.

    The map's ``Provenance`` records the run: the robot, criterion, epsilon and split,
    ``request`` (its JSON, ``MapRequest.to_dict``), the engine's digest, the seconds,
    workers and scenario, and the engine's other statistics.

    ``segments(boxes=...)`` returns a fresh iterator over the segments. Two passes: the
    first reads only the per-task tables (``boxes=False``) and lays out each task's rows;
    the second copies the boxes into preallocated arrays, so no more than one segment's
    boxes are held besides the final map.
    """
    from smap_core.maps.provenance import Provenance
    from smap_core.maps.robot_spec import capture_robot_spec
    from smap_core.maps.smap import SMap

    n = len(problem.lower)
    tasks_rows: dict[int, int] = {}
    levels = 0
    for seg in segments(boxes=False):
        for t, r in zip(seg["tasks"].tolist(), seg["rows"].tolist()):
            tasks_rows.setdefault(int(t), int(r))
        levels = max(levels, seg["evaluated"].shape[1])
    missing = problem.n_tasks - len(tasks_rows)
    if missing:
        raise SmapError(f"{missing} of {problem.n_tasks} tasks have no result: the map would be incomplete")
    order = sorted(tasks_rows)
    offsets, pos = {}, 0
    for t in order:
        offsets[t] = pos
        pos += tasks_rows[t]
    lower, upper = np.empty((pos, n)), np.empty((pos, n))
    status = np.empty(pos, dtype=np.uint8)
    per_level = np.zeros(levels, dtype=np.int64)
    regular = 0.0
    seen: set[int] = set()
    for seg in segments(boxes=True):
        row = 0
        for i, (t, r) in enumerate(zip(seg["tasks"].tolist(), seg["rows"].tolist())):
            if t not in seen:
                seen.add(t)
                o = offsets[t]
                lower[o : o + r], upper[o : o + r], status[o : o + r] = seg["lower"][row : row + r], seg["upper"][row : row + r], seg["status"][row : row + r]
                ev = seg["evaluated"][i]
                per_level[: len(ev)] += ev
                regular += float(seg["regular_volume"][i])
            row += r
    while len(per_level) and per_level[-1] == 0:
        per_level = per_level[:-1]
    if not frame.search_last:
        lower[:, -1], upper[:, -1] = frame.search_lower[-1], frame.search_upper[-1]
    total_volume = float(_volume(problem.lower, problem.upper, problem.searched))
    rob = frame.robot
    stats = {
        "boxes_per_level": per_level,
        "criterion": problem.criterion,
        "boxes_evaluated": int(per_level.sum()),
        "certified_fraction": float(regular / total_volume),
        "task_size": int(problem.task_size),
        **({"attempt_width": float(problem.attempt_width)} if np.isfinite(problem.attempt_width) else {}),
        "boxes_heuristic": int(np.count_nonzero(status == 1)),
        "certified_for": CERTIFIED_FOR,
    }
    stats.update(extra or {})
    provenance = Provenance(
        robot=str(problem.robot),
        robot_digest=rob.digest,
        robot_spec=capture_robot_spec(rob),  # the spec's content, so the map outlives its files
        singularity=rob.singularity,
        criterion=problem.criterion,
        epsilon=problem.epsilon,
        initial_splits=problem.initial_splits,
        scenario=scenario or "",
        engine_digest=engine_digest,
        request=json.dumps(request.to_dict(), sort_keys=True) if request is not None else "",
        seconds=float(seconds),
        workers=int(workers),
        stats=stats,
        cloud=problem.cloud,
    )
    return SMap(lower, upper, status, joints=rob.joint_names, search_lower=frame.search_lower,
                search_upper=frame.search_upper, searched=frame.searched, provenance=provenance)


def default_output(scenario: str | None) -> Path:
    return Path(f"{Path(scenario).stem if scenario else 'map'}.h5")
