"""The run's frontier: work units in flight, their results merged back into tasks.

A task's first work unit holds its initial boxes; each unit returns its stored leaves and
its open frontier as child units (``smap_core.engine.search.search_unit``). ``Frontier``
keeps the open units (earliest task first, then depth-first by key, so few tasks are open
at once), the finished units of the unfinished tasks, and, once a task has no open unit,
merges its leaves (``search.merge_units``) and hands out the proofs of its undecided
boxes as one or two *finish jobs* (``search.prove_singular``), run on a worker like a
unit; their answers make the task's result (``search.finish_task`` does the same in one
process). Only the boxes to prove travel to a worker, not the task's leaves. ``drive`` runs the jobs on a
backend (``LocalBackend`` in this process, the process pool or Dask in ``compute``) and
calls back for each result and at least every ``interval`` seconds.

Nothing depends on the order in which jobs finish: units are keyed by their path in the
split tree and a task's leaves are merged in one canonical order.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from smap_core.engine.search import (PROVEN, SearchProblem, TaskResult, UnitResult, WorkUnit, _volume, boxes_to_prove, merge_units, prove_singular,
                                     search_unit, task_result, task_unit)

MAX_BOXES = 10**9
"""Above this estimate of boxes evaluated a run is refused unless forced."""


@dataclass
class FinishJob:
    """One share of a finished task's proofs of singular boxes: the undecided stored boxes
    ``lower``/``upper`` (with their ``samples``, or None) of ``part`` of ``parts`` (the
    driver merged the task's leaves, ``search.merge_units``)."""

    task: int
    lower: np.ndarray
    upper: np.ndarray
    samples: np.ndarray | None
    part: int = 0
    parts: int = 1


@dataclass
class FinishResult:
    """A finish job's answer: which of its boxes provably contain a singular configuration."""

    task: int
    part: int
    proven: np.ndarray
    """Shape: (B,) bool, per box of the job."""


FINISH_SPLIT_BOXES = 2_000
"""A task with at least this many undecided boxes is proven in two jobs, half of the boxes
each: a large task that finishes last otherwise proves them on one worker while the others
wait (planar3's last task: about 0.1 s of a 1.6 s run, on the 2-core machine)."""


def finish_shares(undecided: np.ndarray) -> list[np.ndarray]:
    """A finished task's undecided boxes (indices) in one or two consecutive shares, one
    finish job each."""
    return np.array_split(undecided, 2 if len(undecided) >= FINISH_SPLIT_BOXES else 1)


def finish_jobs(task: int, lower: np.ndarray, upper: np.ndarray, samples: np.ndarray | None, shares: list[np.ndarray]) -> list[FinishJob]:
    """The finish jobs of a task whose stored boxes are ``lower``/``upper`` (``samples``):
    one per share of its boxes to prove (``finish_shares``)."""
    return [FinishJob(task, lower[s], upper[s], None if samples is None else samples[s], k, len(shares)) for k, s in enumerate(shares)]


def run_job(problem: SearchProblem, job, evaluator) -> UnitResult | FinishResult:
    """Worker side: a ``WorkUnit`` (searched within ``problem.unit_budget``) or a ``FinishJob``."""
    if isinstance(job, FinishJob):
        return FinishResult(job.task, job.part, prove_singular(problem, evaluator, job.lower, job.upper, job.samples))
    return search_unit(problem, job, evaluator, problem.unit_budget)


@dataclass
class _Merged:
    """A task whose units are all done, merged, its proofs in flight."""

    units: list[UnitResult]
    lower: np.ndarray
    upper: np.ndarray
    status: np.ndarray
    shares: list[np.ndarray]
    """The indices of each finish job's boxes."""
    proven: dict[int, np.ndarray]
    """Part -> its answers, as they come back."""


class Frontier:
    """Open units, finished units of open tasks, and the statistics of the run."""

    def __init__(self, problem: SearchProblem, tasks: list[int], restored: dict[int, list[UnitResult]] | None = None):
        self.problem = problem
        self._heap: list[tuple] = []
        self._units: dict[int, list[UnitResult]] = {}
        self._pending: dict[int, int] = {}
        """Task -> units open or in flight."""
        self._finishing: list[FinishJob] = []
        self._merged: dict[int, _Merged] = {}
        """Task -> its merged boxes while its finish jobs run."""
        self._ready: list[TaskResult] = []
        """Finished tasks not yet taken (``take_ready``)."""
        from smap_core.robot.robot import load_robot

        self._rank = load_robot(problem.robot).singularity == "rank"
        self.evaluated = 0
        self.regular = 0.0
        self.leaves = 0
        self.units_done = 0
        for t in tasks:
            self._units[t] = []
            self._pending[t] = 0
            prior = (restored or {}).get(t) or []
            if not prior:
                self._push(task_unit(problem, t))
                continue
            done = {u.key for u in prior}
            for u in prior:
                self._units[t].append(u)
                self.leaves += len(u.status)
                for child in u.children:
                    if child.key not in done:
                        self._push(child)
            if self._pending[t] == 0:
                self._finish(t)

    def _push(self, unit: WorkUnit) -> None:
        heapq.heappush(self._heap, (unit.key, id(unit), unit))
        self._pending[unit.task] += 1

    def requeue(self, job) -> None:
        """A job whose worker died goes back (its count is unchanged)."""
        if isinstance(job, FinishJob):
            self._finishing.append(job)
        else:
            heapq.heappush(self._heap, (job.key, id(job), job))

    def pop(self):
        """The next job: a finish job first (it frees memory), else the earliest open unit."""
        if self._finishing:
            return self._finishing.pop(0)
        if self._heap:
            return heapq.heappop(self._heap)[2]
        return None

    def add(self, res: UnitResult) -> None:
        """A finished unit: its leaves are kept, its children opened."""
        self.units_done += 1
        self.evaluated += int(res.evaluated.sum())
        self.regular += res.regular_volume
        self.leaves += len(res.status)
        self._units[res.task].append(res)
        self._pending[res.task] -= 1
        for child in res.children:
            self._push(child)
        if self._pending[res.task] == 0:
            self._finish(res.task)

    def _finish(self, task: int) -> None:
        """A task whose units are all done: its leaves merged here, its undecided boxes'
        proofs handed out as finish jobs (none: the task is ready)."""
        units = self._units.pop(task)
        lower, upper, status, samples = merge_units(units)
        undecided = boxes_to_prove(self.problem, self._rank, status)
        if not undecided.size:
            self._ready.append(task_result(self.problem, task, units, lower, upper, status))
            return
        shares = finish_shares(undecided)
        self._merged[task] = _Merged(units, lower, upper, status, shares, {})
        self._finishing.extend(finish_jobs(task, lower, upper, samples, shares))

    def finished_part(self, res: FinishResult) -> None:
        """A finish job's answers; the task is ready once every part is back."""
        m = self._merged[res.task]
        m.proven[res.part] = res.proven
        if len(m.proven) < len(m.shares):
            return
        del self._merged[res.task]
        status = m.status.copy()
        for k, share in enumerate(m.shares):
            status[share[m.proven[k]]] = PROVEN
        self._ready.append(task_result(self.problem, res.task, m.units, m.lower, m.upper, status))

    def take_ready(self) -> list[TaskResult]:
        """The tasks finished since the last call (each once)."""
        ready, self._ready = self._ready, []
        for res in ready:
            self._pending.pop(res.task, None)
        return ready

    @property
    def open_boxes(self) -> int:
        return int(sum(len(u.lower) for _, _, u in self._heap))

    @property
    def open_units(self) -> int:
        return len(self._heap)

    @property
    def empty(self) -> bool:
        return not self._heap and not self._finishing


class _Handle:
    def __init__(self, job):
        self.job = job


class LocalBackend:
    """Jobs run one at a time in this process (``workers=1``)."""

    def __init__(self, problem: SearchProblem, evaluator):
        self.problem, self.ev = problem, evaluator
        self.slots = 1

    def submit(self, job):
        return _Handle(job)

    def wait(self, handles, timeout: float):
        return handles[:1]

    def result(self, handle):
        return run_job(self.problem, handle.job, self.ev)

    def close(self, ok: bool = True) -> None:
        pass

    def join(self) -> None:
        pass


def drive(frontier: Frontier, backend, *, on_unit: Callable[[UnitResult], None], on_task: Callable[[TaskResult], None],
          tick: Callable[[], None], interval: float = 5.0, window: int | None = None) -> None:
    """Run every job of ``frontier`` on ``backend`` until none is open or in flight.

    ``backend``: ``submit(job) -> handle``, ``wait(handles, timeout) -> done handles``,
    ``result(handle)``, ``slots`` (parallel workers). ``submit`` and ``result`` may raise
    one of ``backend.lost`` to report a lost worker: the job and every job in flight go
    back to the frontier and ``backend.restart()`` replaces the workers (it raises once
    they keep failing). ``tick`` is called after each
    result and at least every ``interval`` seconds while jobs run (the first time after the
    first result or ``interval`` seconds, once the workers are up).
    """
    window = window or 2 * max(1, backend.slots)
    inflight: dict = {}
    last = time.monotonic()
    lost = getattr(backend, "lost", ())

    def replace_backend(job) -> None:
        # the lost worker's job and every job in flight go back; the backend starts anew
        frontier.requeue(job)
        for other in list(inflight):
            frontier.requeue(inflight.pop(other))
        backend.restart()

    for task in frontier.take_ready():  # restored tasks with nothing left to prove
        on_task(task)
    while not frontier.empty or inflight:
        while len(inflight) < window and not frontier.empty:
            job = frontier.pop()
            try:
                # a worker may die at any time: the pool then refuses new jobs too, before
                # ``wait`` returns the lost ones (the race a crash test hit now and then)
                handle = backend.submit(job)
            except lost:
                replace_backend(job)
                continue
            inflight[handle] = job
        timeout = max(0.0, interval - (time.monotonic() - last))
        done = backend.wait(list(inflight), timeout)
        for h in done:
            job = inflight.pop(h)
            try:
                res = backend.result(h)
            except lost:
                replace_backend(job)
                break
            if isinstance(job, FinishJob):
                frontier.finished_part(res)
            else:
                frontier.add(res)
                on_unit(res)
            for task in frontier.take_ready():
                on_task(task)
        if done or time.monotonic() - last >= interval:
            tick()
            last = time.monotonic()


def estimate_boxes(problem: SearchProblem, samples: int = 4096, seed: int = 0) -> dict:
    """The engine's estimate of the boxes a search evaluates, from a float sampling.

    The finest cells are those of the widest-side bisection down to ``epsilon`` (``2^k``
    of them). ``samples`` random finest cells are probed at their corners and centre
    (float ``det J*``, as the pre-pass does); the fraction ``f`` with a sign change must
    all be stored. Every stored cell and each of its ancestors is evaluated, its sibling
    too: the estimate is ``EVAL_PER_SIGN_CELL * f * 2^k`` evaluations (the factor is
    measured on planar3, spatial6 and spatial6-small; it is a lower bound where the
    criterion fails far from the singular set). Returns ``cells``, ``sign_fraction``,
    ``boxes`` (the estimate).
    """
    from smap_core.engine.boxes import corner_points
    from smap_core.robot.robot import load_robot

    lo, hi, s = np.asarray(problem.lower, float), np.asarray(problem.upper, float), np.asarray(problem.searched)
    width = np.where(s, hi - lo, 0.0)
    splits = np.zeros(len(lo), dtype=np.int64)
    w = width.copy()
    while w.max() > problem.epsilon and splits.sum() < 200:
        i = int(np.argmax(w))
        w[i] *= 0.5
        splits[i] += 1
    k = int(splits.sum())
    rng = np.random.default_rng(seed)
    idx = np.floor(rng.random((samples, len(lo))) * (2.0**splits)).astype(float)
    clo = np.where(s, lo + idx * w, lo)
    chi = np.where(s, np.minimum(clo + w, hi), hi)
    robot = load_robot(problem.robot)
    axes = [int(i) for i in np.flatnonzero(s)]
    pts = np.concatenate([corner_points(clo, chi, axes), 0.5 * (clo + chi)[:, None]], axis=1)
    with np.errstate(all="ignore"):
        if robot.singularity == "rank":  # a wide J*: the pre-pass's det(J* Q) (probes.rank_probe_values)
            from smap_core.engine.probes import rank_probe_values

            det = rank_probe_values(robot.generalized_jacobian, 0.5 * (clo + chi), pts)
        else:
            det = robot.det_generalized_jacobian(pts.reshape(-1, len(lo))).reshape(pts.shape[:2])
    f = float(np.mean((det.max(axis=1) > 0) & (det.min(axis=1) < 0)))
    cells = 2.0**k
    return {"cells": cells, "sign_fraction": f, "boxes": EVAL_PER_SIGN_CELL * f * cells, "volume": float(_volume(lo, hi, s))}


EVAL_PER_SIGN_CELL = 5.0
