"""``compute_map``: run the branch and bound over a backend and return an ``SMap``.

The work is split into fixed tasks (``smap_core.engine.search``: a contiguous range of initial
boxes each, fixed by the problem, never by the workers), searched in work units of at most
``unit_budget`` evaluated boxes whose open frontier becomes new units
(``smap_core.engine.schedule``). Units run in a pool of worker processes (``spawn``-safe:
each worker loads the robot once) or on a Dask cluster (``smap_core.engine.distributed``);
a task's leaves are merged in one canonical order and tasks are put back in task order, so
the map is the same for any unit budget, any number of workers and either backend.

Around the search:

* pruning (paper III-D, ``smap_core.engine.pruning``): a point cloud computed once, before the
  tasks, stored in the problem (every worker gets it) and in the map;
* checkpoints (``smap_core.engine.checkpoint``): finished tasks and finished units (with the
  open frontier) stream to a folder beside the output, a resumed run reopens the frontier
  and ends with the very same map;
* faults: a crashed worker process breaks the pool; it is replaced and the unfinished
  units are submitted again (units are idempotent and keyed by their path, so nothing is
  lost or counted twice).
"""

from __future__ import annotations

import os
import signal
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from smap_core.errors import SmapError
from smap_core.engine.lifetime import bind_to_parent, parent_token
from smap_core.engine.schedule import run_job
from smap_core.engine.search import SearchProblem, TaskResult, _Evaluator, _volume, make_evaluator, search_task, warm

_WORKER_EVALUATOR: _Evaluator | None = None
_FAULT_ENV = "SMAP_FAULT_CRASH_TASK"
"""Fault injection for the tests: ``"TASK:FLAGFILE"`` makes the worker running task TASK
exit abruptly once (it creates FLAGFILE first; an existing FLAGFILE disarms it)."""
MAX_POOL_RESTARTS = 5
"""Consecutive pool breakdowns without a finished task before the run gives up."""
CERTIFIED_FOR = ("the robot model's float64 parameters (robot_digest) and the float64 constants the engine derives from them (mass sums, 1/m); "
                 "docs/conventions.md, 'What is certified'")
"""A map's ``certified_for`` provenance: what exactly its proof is about."""
MAX_TASK_SIZE = 64
UNIT_BUDGET = 32768
"""Boxes a work unit evaluates before it splits its open frontier into new units: a few
seconds of one core (spatial6-full: ~12,000 boxes per second), so progress and checkpoints
come often and 2 or 200 workers share the load. Smaller units mean smaller batches and a
fixed cost per criterion call that weighs more: planar3 took about 10 % more CPU at 8,192."""
PROGRESS_INTERVAL_S = 5.0
TASKS_TARGET = 16
"""Default task size: ``2^N / 16`` initial boxes, at most 64 (planar3: 16 tasks of 16,
spatial6: 16 of 64, spatial6-fine: 1024 tasks of 64, fine enough for checkpoints and load
balance). Measured: planar3 with 64 tasks of 4 took 19.2 s, with 16 of 16 15.8 s (each
criterion call costs ~20 ms however small its batch); 64 initial boxes per task run as
fast as 256."""


def _init_worker(problem: SearchProblem, parent_pid: int | None = None) -> None:
    global _WORKER_EVALUATOR
    if parent_pid is not None:  # die with the parent, however it dies (smap_core.engine.lifetime)
        bind_to_parent(parent_pid)
    # Ctrl-C reaches the whole process group: the main process handles it and stops the pool.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a forked worker does not run its parent's handler
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _WORKER_EVALUATOR = make_evaluator(problem)


START_METHOD_ENV = "SMAP_START_METHOD"
"""Environment variable naming the pool's start method (``fork`` or ``spawn``)."""


def pool_context(problem: SearchProblem):
    """The multiprocessing context of the process pool, made ready for ``problem``.

    ``fork`` where the platform has it (Linux), after warming this process's evaluator
    (``search.warm``: the robot loaded, its programs recorded, every compiled kernel loaded
    from numba's cache): the workers start as copies of a ready process instead of each
    importing smap and loading its kernels (about 1 s of each worker's start-up on the
    2-core machine, most of a planar3 map's fixed cost). The pool starts all its workers
    at its first submit, before its manager thread exists (``ProcessPoolExecutor`` does so
    for ``fork``), and a worker resets the signal handlers it inherits. ``spawn``
    elsewhere, or with ``SMAP_START_METHOD=spawn``.
    """
    method = os.environ.get(START_METHOD_ENV) or ("fork" if sys.platform.startswith("linux") else "spawn")
    if method not in ("fork", "spawn", "forkserver"):
        raise SmapError(f"{START_METHOD_ENV} must be fork, spawn or forkserver, got {method!r}")
    if method == "fork":
        warm(make_evaluator(problem))
    return get_context(method)


def _maybe_crash(task: int) -> None:
    spec = os.environ.get(_FAULT_ENV)
    if not spec:
        return
    which, _, flag = spec.partition(":")
    if int(which) == task and flag and not os.path.exists(flag):
        Path(flag).touch()
        os._exit(70)


def _run_task(task: int) -> TaskResult:
    _maybe_crash(task)
    return search_task(_WORKER_EVALUATOR.problem, task, _WORKER_EVALUATOR)


def _run_job(job):
    """Worker side: one work unit or finish job (``schedule.run_job``)."""
    _maybe_crash(job.task)
    return run_job(_WORKER_EVALUATOR.problem, job, _WORKER_EVALUATOR)


class PoolBackend:
    """Jobs on a process pool (``pool_context``); a broken pool is replaced (``drive`` requeues)."""

    lost = (BrokenProcessPool,)

    def __init__(self, problem: SearchProblem, workers: int):
        self.problem, self.slots, self.restarts = problem, int(workers), 0
        self._start()

    def _start(self) -> None:
        self.pool = ProcessPoolExecutor(max_workers=self.slots, mp_context=pool_context(self.problem), initializer=_init_worker, initargs=(self.problem, parent_token()))

    def submit(self, job):
        # The pool spawns its processes here: with SIGINT blocked, they start (and stay) deaf
        # to the terminal's Ctrl-C, which reaches this process once unblocked.
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            return self.pool.submit(_run_job, job)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    def wait(self, handles, timeout: float):
        return wait(handles, timeout=timeout, return_when=FIRST_COMPLETED)[0]

    def result(self, handle):
        res = handle.result()
        self.restarts = 0
        return res

    def restart(self) -> None:
        _kill_pool(self.pool)
        self.restarts += 1
        if self.restarts > MAX_POOL_RESTARTS:
            raise SmapError(f"worker processes keep crashing ({self.restarts} pool breakdowns in a row)")
        warnings.warn("a worker process died; restarting the pool for the unfinished work units", RuntimeWarning, stacklevel=2)
        self._start()

    def close(self, ok: bool = True) -> None:
        if ok:
            self.pool.shutdown(wait=True)
        else:
            _kill_pool(self.pool)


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


@dataclass(frozen=True)
class PruneOptions:
    """Heuristic pruning (paper III-D): the cloud's parameters and the volume threshold."""

    starts: int = 100_000
    keep: float = 0.1
    iterations: int = 25
    levels: int = 2
    """Boxes at most ``levels`` bisections above the finest level may be pruned (measured on
    16 sheet tasks of spatial6: 1.45x fewer evaluations for 1.4x the map volume)."""
    volume: float | None = None
    """Explicit volume threshold (searched coordinates, rad^d); overrides ``levels``."""
    seed: int = 0

    def __post_init__(self) -> None:
        if self.levels < 0:
            raise SmapError(f"prune levels must be >= 0, got {self.levels}")
        if self.volume is not None and not (np.isfinite(self.volume) and self.volume > 0):
            raise SmapError(f"prune volume must be a positive number, got {self.volume}")
        from smap_core.engine.pruning import CloudOptions

        CloudOptions(starts=self.starts, keep=self.keep, iterations=self.iterations, seed=self.seed)  # validates


def build_problem(
    scenario: str | None = None,
    *,
    robot: str | None = None,
    lower: Any = None,
    upper: Any = None,
    epsilon: float | None = None,
    initial_splits: int | None = None,
    search_last: bool | None = None,
    criterion: str | None = None,
    batch_size: int = 2048,
    prepass: bool = True,
    task_size: int | None = None,
    unit_budget: int | None = None,
    attempt_width: float | None = None,
) -> tuple[SearchProblem, dict]:
    """Resolve a scenario and/or explicit options into a ``SearchProblem`` and the map's frame."""
    from smap_core.engine.certificates import check_criterion, default_criterion
    from smap_core.robot.robot import load_robot
    from smap_core.engine.scenario import check_box, load_scenario

    if scenario is not None:
        sc = load_scenario(scenario)
        robot = robot or sc.robot
        lower = sc.lower if lower is None else lower
        upper = sc.upper if upper is None else upper
        epsilon = sc.epsilon if epsilon is None else epsilon
        initial_splits = sc.initial_splits if initial_splits is None else initial_splits
        search_last = sc.search_last if search_last is None else search_last
        attempt_width = sc.attempt_width if attempt_width is None else attempt_width
    if robot is None:
        raise SmapError("give a scenario or a robot (with --lower/--upper/--epsilon/--splits)")
    rob = load_robot(robot)
    n = rob.n
    criterion = criterion or default_criterion(rob.singularity)
    check_criterion(criterion, n, rob.task_dim, rob.name)
    lower = rob.lower if lower is None else rob.check_q(lower, "lower")
    upper = rob.upper if upper is None else rob.check_q(upper, "upper")
    if lower.shape != (n,) or upper.shape != (n,):
        raise SmapError(f"lower and upper must have {n} values, one per free joint")
    check_box(rob, lower, upper, "search box")
    if epsilon is None or initial_splits is None:
        raise SmapError("epsilon and the number of initial splits are required without a scenario")
    search_last = bool(search_last)
    eval_lo, eval_hi = lower.astype(float).copy(), upper.astype(float).copy()
    map_lo, map_hi = eval_lo.copy(), eval_hi.copy()
    searched = eval_hi > eval_lo
    if not search_last:
        # Singularities do not depend on the last joint (paper II-B): hold it, store its range.
        hold = 0.5 * (eval_lo[-1] + eval_hi[-1])
        eval_lo[-1] = eval_hi[-1] = hold
        map_lo[-1], map_hi[-1] = rob.lower[-1], rob.upper[-1]
        searched[-1] = False
    if not np.any(searched):
        raise SmapError("nothing to search: every coordinate is held (lower == upper)")
    if task_size is None:
        task_size = max(1, min(MAX_TASK_SIZE, 2 ** int(initial_splits) // TASKS_TARGET))
    if int(task_size) < 1:
        raise SmapError(f"task size must be at least 1 initial box, got {task_size}")
    problem = SearchProblem(
        robot=str(robot),
        lower=eval_lo,
        upper=eval_hi,
        searched=searched,
        epsilon=float(epsilon),
        initial_splits=int(initial_splits),
        criterion=criterion,
        batch_size=batch_size,
        task_size=int(task_size),
        prepass=prepass,
        unit_budget=int(UNIT_BUDGET if unit_budget is None else unit_budget),
        attempt_width=float("inf") if attempt_width is None else float(attempt_width),
    )
    frame = {"robot": rob, "search_lower": map_lo, "search_upper": map_hi, "searched": searched, "search_last": search_last}
    return problem, frame


def identity(problem: SearchProblem, frame: dict, scenario: str | None, prune: PruneOptions | None) -> dict:
    """What makes two runs the same computation (JSON-able): checked on resume."""
    from smap_core._version import __version__

    return {
        "scenario": str(scenario or ""),
        "robot": str(problem.robot),
        "robot_digest": frame["robot"].digest,
        "software_version": __version__,
        "lower": [float(x) for x in problem.lower],
        "upper": [float(x) for x in problem.upper],
        "searched": [bool(x) for x in problem.searched],
        "epsilon": float(problem.epsilon),
        "initial_splits": int(problem.initial_splits),
        "criterion": problem.criterion,
        "batch_size": int(problem.batch_size),
        "task_size": int(problem.task_size),
        "prepass": bool(problem.prepass),
        "unit_budget": int(problem.unit_budget),
        "attempt_width": float(problem.attempt_width) if np.isfinite(problem.attempt_width) else None,
        "prune": None if prune is None else asdict(prune),
        "engine_digest": engine_digest(),
    }


def engine_digest() -> str:
    """SHA-256 of the sources that decide the map: ``smap_core/engine``, ``robot`` and ``arith``."""
    import hashlib

    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for sub in ("arith", "robot", "engine"):
        for f in sorted((root / sub).rglob("*.py")):
            h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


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


def compute_map(
    scenario: str | None = None,
    *,
    robot: str | None = None,
    lower: Any = None,
    upper: Any = None,
    epsilon: float | None = None,
    initial_splits: int | None = None,
    search_last: bool | None = None,
    criterion: str | None = None,
    workers: int | None = None,
    progress: Callable[[Progress], None] | None = None,
    batch_size: int = 2048,
    prepass: bool = True,
    prune: bool | PruneOptions = False,
    checkpoint: str | os.PathLike | None = None,
    checkpoint_every: float = 60.0,
    resume: bool = False,
    scheduler: str | None = None,
    dask_local: int | None = None,
    task_size: int | None = None,
    unit_budget: int | None = None,
    attempt_width: float | None = None,
    max_boxes: float | None = None,
    progress_interval: float = PROGRESS_INTERVAL_S,
    on_boxes: Callable[[StoredBoxes], None] | None = None,
):
    """Compute a certified S-Map. Returns an ``SMap`` (not yet saved; ``SMap.save``).

    A scenario name (``planar3``, ``spatial6``, ``spatial6-fine``, ``spatial6-small``,
    ``spatial7``, ...) or file gives the defaults; explicit options override them.
    ``workers`` defaults to all cores; ``workers=1`` runs in this process. The result is
    the same for any ``workers``. ``criterion`` defaults to ``pc2`` for a square ``J*`` and
    to ``pr2`` for a redundant arm (``rank J* < 6``, docs/redundant.md); a determinant
    criterion on a redundant arm, or a robot with fewer free joints than task coordinates,
    is refused (``SmapError``).

    Keyword-only extras: ``prune`` (True or ``PruneOptions``: heuristic pruning, paper
    III-D); ``checkpoint`` (a folder, e.g. ``checkpoint.default_path(out)``) written every
    ``checkpoint_every`` seconds, and ``resume`` to continue from it (refused if it is of
    another computation; an existing checkpoint is never overwritten without ``resume``:
    delete it first); ``scheduler`` (``tcp://HOST:PORT`` of a Dask scheduler) or
    ``dask_local`` (workers of a local Dask cluster) instead of the process pool;
    ``task_size`` (initial boxes per task; default ``2^N / 16``, at most 64);
    ``unit_budget`` (boxes a work unit evaluates before its open frontier becomes new
    units; the map does not depend on it); ``attempt_width`` (the criterion is tried only
    on boxes at most this wide: ``SearchProblem.attempt_width``; a scenario may set it);
    ``max_boxes`` (refuse, before anything is
    written, a run whose estimated boxes evaluated pass it: the CLI passes
    ``schedule.MAX_BOXES`` unless ``--force``); ``progress`` is called at least every
    ``progress_interval`` seconds; ``on_boxes`` (in this process, as each work unit's and
    each task's result arrives) receives the boxes stored so far as ``StoredBoxes`` (the
    tasks and units of a resumed run's checkpoint are not sent again).
    """
    problem, frame = build_problem(
        scenario, robot=robot, lower=lower, upper=upper, epsilon=epsilon, initial_splits=initial_splits,
        search_last=search_last, criterion=criterion, batch_size=batch_size, prepass=prepass, task_size=task_size,
        unit_budget=unit_budget, attempt_width=attempt_width,
    )
    from smap_core.engine.schedule import estimate_boxes

    estimate = estimate_boxes(problem)
    if max_boxes is not None and estimate["boxes"] > max_boxes:
        raise SmapError(f"epsilon {problem.epsilon:g} would need about {estimate['boxes']:.2g} boxes evaluated (engine estimate: {100 * estimate['sign_fraction']:.1f}% of {estimate['cells']:.2g} finest cells change sign), over {max_boxes:.0e}: pass --force to run it anyway")
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise SmapError(f"workers must be at least 1, got {workers}")
    if scheduler is not None and dask_local is not None:
        raise SmapError("give either a Dask scheduler address or a local cluster size, not both")
    if dask_local is not None and int(dask_local) < 1:
        raise SmapError(f"dask_local must be at least 1 worker, got {dask_local}")
    prune_opts = (PruneOptions() if prune is True else prune) or None
    if prune_opts is not None and frame["robot"].singularity == "rank":
        raise SmapError(f"heuristic pruning descends |det J*|, which a redundant arm's {frame['robot'].task_dim}x{frame['robot'].n} J* does not have: run without --prune")
    ident = identity(problem, frame, scenario, prune_opts)
    t0 = time.perf_counter()
    extra: dict[str, Any] = {}
    from smap_core.engine.checkpoint import Checkpoint

    ck = None
    cloud = None
    if checkpoint is not None:
        ck_path = Path(checkpoint)
        if scheduler is not None:
            from smap_core.engine.distributed import CONNECT_TIMEOUT_S, _probe

            _probe(scheduler, CONNECT_TIMEOUT_S)  # before anything is written
        if (ck_path / "problem.h5").is_file() and (resume or any(ck_path.glob("part-*.h5"))):
            if not resume:
                raise SmapError(f"a checkpoint of an unfinished run exists at {ck_path}: pass --resume to continue it, or delete it")
            ck = Checkpoint.open(ck_path, ident, every=checkpoint_every)
            cloud = ck.cloud
            extra["resumed_tasks"] = len(ck.completed)
    if prune_opts is not None:
        if ck is None:
            cloud, volume, cstats = make_cloud(problem, prune_opts)
            extra.update(cstats)
        else:
            volume = prune_volume(problem, prune_opts)
        problem = replace(problem, cloud=cloud, prune_volume=volume)
        extra["prune_volume"] = volume
    if checkpoint is not None and ck is None:
        ck = Checkpoint.create(checkpoint, ident, cloud, every=checkpoint_every)
    done = set(ck.completed) if ck is not None else set()
    tasks = [t for t in range(problem.n_tasks) if t not in done]
    memory = _MemoryStore()
    sink = ck.add if ck is not None else memory.add
    from smap_core.engine.schedule import Frontier, LocalBackend, drive

    restored = ck.open_units if ck is not None else {}
    extra["resumed_units"] = sum(len(v) for v in restored.values())
    frontier = Frontier(problem, tasks, restored)
    if dask_local is not None or scheduler is not None:
        from smap_core.engine.distributed import DaskBackend

        backend = DaskBackend(problem, scheduler=scheduler, local_workers=dask_local)
        workers_used = backend.slots
    elif workers == 1:
        backend = LocalBackend(problem, make_evaluator(problem))
        workers_used = 1
    else:
        backend = PoolBackend(problem, workers)
        workers_used = workers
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
        if not frame["search_last"]:  # as assemble_segments stores them: the held last joint spans its range
            lo, hi = lo.copy(), hi.copy()
            lo[:, -1], hi[:, -1] = frame["search_lower"][-1], frame["search_upper"][-1]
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
        drive(frontier, backend, on_unit=on_unit, on_task=on_task, tick=tick, interval=progress_interval)
        ok = True
    finally:
        backend.close(ok)
        if ck is not None:
            ck.flush()
    extra["units"] = frontier.units_done
    extra["estimated_boxes"] = float(estimate["boxes"])
    if ck is not None:
        extra["checkpoint_flushes"] = ck.flushes
        extra["checkpoint_seconds"] = ck.flush_seconds
    seconds = time.perf_counter() - t0
    parts = ck.iter_segments if ck is not None else memory.segments
    return assemble_segments(problem, frame, parts, seconds=seconds, workers=workers_used, scenario=scenario, extra=extra)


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


def _consume(problem, results: Iterable[TaskResult], sink, progress, t0, *, n_total: int, n_done: int, prior=None) -> None:
    total_volume = float(_volume(problem.lower, problem.upper, problem.searched))
    stats = {"evaluated": 0, "stored": prior.rows if prior is not None else 0, "regular": 0.0, "done": n_done}
    for res in results:
        sink(res)
        stats["done"] += 1
        stats["evaluated"] += int(res.evaluated.sum())
        stats["stored"] += len(res.status)
        stats["regular"] += res.regular_volume
        if progress is not None:
            progress(Progress(stats["done"], n_total, stats["evaluated"], stats["stored"], stats["regular"] / total_volume, time.perf_counter() - t0))


def pool_results(problem: SearchProblem, tasks: Iterable[int], *, workers: int) -> Iterator[TaskResult]:
    """Results of ``tasks`` as they finish, from a process pool (``pool_context``; or in-process).

    A worker that dies (``BrokenProcessPool``: killed, out of memory, crashed) breaks the
    pool; a new pool takes the unfinished tasks. After ``MAX_POOL_RESTARTS`` breakdowns in
    a row with no task finished, ``SmapError``.
    """
    remaining = list(tasks)
    if workers == 1 or len(remaining) <= 1:
        ev = make_evaluator(problem)
        for task in remaining:
            yield search_task(problem, task, ev)
        return
    restarts = 0
    while remaining:
        pool = ProcessPoolExecutor(max_workers=min(workers, len(remaining)), mp_context=pool_context(problem), initializer=_init_worker, initargs=(problem, parent_token()))
        finished: set[int] = set()
        broken = False
        try:
            futures = {pool.submit(_run_task, t): t for t in remaining}
            pending = set(futures)
            while pending:
                ready, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in ready:
                    try:
                        res = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    finished.add(futures[fut])
                    restarts = 0
                    yield res
                if broken:
                    break
        except BaseException:
            _kill_pool(pool)
            raise
        if broken:
            _kill_pool(pool)
            restarts += 1
            if restarts > MAX_POOL_RESTARTS:
                raise SmapError(f"worker processes keep crashing ({restarts} pool breakdowns in a row); {len(remaining) - len(finished)} tasks unfinished")
            warnings.warn(f"a worker process died; restarting the pool for the {len(remaining) - len(finished)} unfinished tasks", RuntimeWarning, stacklevel=2)
        else:
            pool.shutdown(wait=True)
        remaining = [t for t in remaining if t not in finished]


def _kill_pool(pool: ProcessPoolExecutor) -> None:
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        try:
            proc.terminate()
        except Exception:  # noqa: BLE001 - already gone
            pass
    for proc in procs:
        try:
            proc.join(timeout=5)
        except Exception:  # noqa: BLE001
            pass


def run_tasks(problem: SearchProblem, tasks, *, workers: int, progress=None, t0: float | None = None, on_result=None) -> dict[int, TaskResult]:
    """Run ``tasks`` (indices) on the process pool; results by index; ``on_result`` sees each one."""
    t0 = time.perf_counter() if t0 is None else t0
    tasks = list(tasks)
    store = _MemoryStore()

    def sink(res: TaskResult) -> None:
        store.add(res)
        if on_result is not None:
            on_result(res)

    _consume(problem, pool_results(problem, tasks, workers=workers), sink, progress, t0, n_total=len(tasks), n_done=0)
    return store.results


def assemble(problem: SearchProblem, frame: dict, results: dict[int, TaskResult], *, seconds: float, workers: int, scenario: str | None, extra: dict | None = None):
    """Put task results (by index) in task order into an ``SMap``."""
    parts = [results[t] for t in sorted(results)]
    return assemble_segments(problem, frame, lambda boxes=True: iter([_segment_of(parts, boxes)] if parts else []), seconds=seconds, workers=workers, scenario=scenario, extra=extra)


def assemble_segments(problem: SearchProblem, frame: dict, segments: Callable[..., Iterable[dict]], *, seconds: float, workers: int, scenario: str | None, extra: dict | None = None):
    """Build the ``SMap`` from result segments (checkpoint files or memory), in task order.

    ``segments(boxes=...)`` returns a fresh iterator over the segments. Two passes: the
    first reads only the per-task tables (``boxes=False``) and lays out each task's rows;
    the second copies the boxes into preallocated arrays, so no more than one segment's
    boxes are held besides the final map.
    """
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
    if not frame["search_last"]:
        lower[:, -1], upper[:, -1] = frame["search_lower"][-1], frame["search_upper"][-1]
    total_volume = float(_volume(problem.lower, problem.upper, problem.searched))
    rob = frame["robot"]
    stats = {
        "boxes_per_level": per_level,
        "seconds": float(seconds),
        "workers": int(workers),
        "criterion": problem.criterion,
        "boxes_evaluated": int(per_level.sum()),
        "certified_fraction": float(regular / total_volume),
        "scenario": scenario or "",
        "task_size": int(problem.task_size),
        **({"attempt_width": float(problem.attempt_width)} if np.isfinite(problem.attempt_width) else {}),
        "boxes_heuristic": int(np.count_nonzero(status == 1)),
        "certified_for": CERTIFIED_FOR,
    }
    stats.update(extra or {})
    return SMap(
        lower,
        upper,
        status,
        joints=rob.joint_names,
        search_lower=frame["search_lower"],
        search_upper=frame["search_upper"],
        searched=frame["searched"],
        robot=str(problem.robot),
        robot_digest=rob.digest,
        robot_spec=capture_robot_spec(rob),  # the spec's content, so the map outlives its files
        criterion=problem.criterion,
        singularity=rob.singularity,
        epsilon=problem.epsilon,
        initial_splits=problem.initial_splits,
        stats=stats,
        cloud=problem.cloud,
    )


def default_output(scenario: str | None) -> Path:
    return Path(f"{Path(scenario).stem if scenario else 'map'}.h5")
