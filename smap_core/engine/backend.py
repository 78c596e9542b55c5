"""Where a computation runs: ``Backend`` (a value) and the runners it opens.

``Backend`` names one of three places: this process (``"process"``), a pool of N worker
processes (``"pool:N"``; ``"pool"``: one per core) or a Dask cluster (``"tcp://HOST:PORT"``
of a running scheduler, ``"dask:N"`` for a local cluster of N workers started for the run).
The map is the same, box for box, on every backend (``schedule``: units keyed by their
path, tasks merged in one canonical order).

``open_backend`` makes the runner ``schedule.drive`` uses: ``schedule.LocalBackend``,
``PoolBackend`` (below) or ``distributed.DaskBackend``. The pool is ``spawn``-safe (each
worker loads the robot once) and forks a warmed process where it can (``pool_context``);
a crashed worker breaks the pool, which is replaced and given the unfinished work units
again (units are idempotent and keyed by their path, so nothing is lost or counted twice).
"""

from __future__ import annotations

import os
import signal
import sys
import warnings
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Literal

from smap_core.engine.lifetime import bind_to_parent, parent_token
from smap_core.engine.schedule import run_job
from smap_core.engine.search import SearchProblem, _Evaluator, make_evaluator, warm
from smap_core.errors import SmapError

BackendKind = Literal["process", "pool", "dask"]


@dataclass(frozen=True)
class Backend:
    """Where a computation runs: ``Backend.parse("pool:4")``, ``Backend("dask", address="tcp://h:8786")``."""

    kind: BackendKind = "pool"
    """``process``: this process; ``pool``: worker processes; ``dask``: a Dask cluster."""
    workers: int | None = None
    """``pool``: worker processes (None: one per core, or this process on a single core);
    ``dask``: workers of a local cluster started for the run (None with an ``address``)."""
    address: str | None = None
    """``dask``: the scheduler's ``tcp://HOST:PORT``; None: a local cluster of ``workers``."""

    def __post_init__(self) -> None:
        if self.kind not in ("process", "pool", "dask"):
            raise SmapError(f"unknown backend kind {self.kind!r}: choose process, pool or dask")
        if self.workers is not None:
            if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
                raise SmapError(f"workers must be at least 1, got {self.workers!r}")
        if self.kind == "process" and (self.workers not in (None, 1) or self.address):
            raise SmapError("the process backend runs in this process: it takes no workers or address")
        if self.kind == "pool" and self.address:
            raise SmapError("a process pool takes no scheduler address (use a dask backend)")
        if self.kind == "dask":
            if self.address is not None and self.workers is not None:
                raise SmapError("give either a Dask scheduler address or a local cluster size, not both")
            if self.address is None and self.workers is None:
                raise SmapError("a Dask backend needs a scheduler address (tcp://HOST:PORT) or a local cluster size (dask:N)")
            if self.address is not None and not isinstance(self.address, str):
                raise SmapError(f"bad Dask scheduler address {self.address!r}: expected tcp://HOST:PORT")

    @classmethod
    def parse(cls, text: str) -> Backend:
        """``process``, ``pool``, ``pool:N``, ``dask:N`` (a local cluster) or a scheduler address ``tcp://HOST:PORT``."""
        s = str(text).strip()
        if "://" in s:
            return cls("dask", address=s)
        kind, _, count = s.partition(":")
        if kind not in ("process", "pool", "dask") or (kind == "process" and count) or (kind == "dask" and not count):
            raise SmapError(f"bad backend {text!r}: expected process, pool, pool:N, dask:N or tcp://HOST:PORT")
        if not count:
            return cls(kind)
        try:
            n = int(count)
        except ValueError:
            raise SmapError(f"bad backend {text!r}: {count!r} is not a number of workers") from None
        return cls(kind, workers=n)

    @classmethod
    def of(cls, value: Backend | str | None) -> Backend:
        """``value`` as a ``Backend``: a ``Backend`` as is, a string parsed, None the default (a pool of all cores)."""
        if value is None:
            return cls()
        if isinstance(value, Backend):
            return value
        if isinstance(value, str):
            return cls.parse(value)
        raise SmapError(f"backend must be a Backend or a string such as 'pool:4', got {value!r}")

    @classmethod
    def from_options(cls, *, workers: int | None = None, scheduler: str | None = None, dask_local: int | None = None) -> Backend:
        """The backend of the former ``workers`` / ``scheduler`` / ``dask_local`` spellings
        (``workers=1``: this process). ``SmapError`` where two of them are given."""
        if scheduler is not None and dask_local is not None:
            raise SmapError("give either a Dask scheduler address or a local cluster size, not both")
        if scheduler is not None:
            return cls("dask", address=str(scheduler))
        if dask_local is not None:
            if int(dask_local) < 1:
                raise SmapError(f"dask_local must be at least 1 worker, got {dask_local}")
            return cls("dask", workers=int(dask_local))
        if workers is None:
            return cls()
        if int(workers) < 1:
            raise SmapError(f"workers must be at least 1, got {workers}")
        return cls("process") if int(workers) == 1 else cls("pool", workers=int(workers))

    def resolved(self) -> Backend:
        """A pool's worker count filled in (one per core); a pool of all cores on one core is this process."""
        if self.kind == "pool" and self.workers is None:
            n = os.cpu_count() or 1
            return Backend("process") if n == 1 else Backend("pool", workers=n)
        return self

    def __str__(self) -> str:
        if self.kind == "process":
            return "process"
        if self.kind == "pool":
            return "pool" if self.workers is None else f"pool:{self.workers}"
        return self.address if self.address else f"dask:{self.workers}"


def open_backend(backend: Backend, problem: SearchProblem):
    """The runner of ``backend`` for ``problem`` (``schedule.drive``'s backend); its ``slots`` are its workers."""
    from smap_core.engine.schedule import LocalBackend

    backend = backend.resolved()
    if backend.kind == "dask":
        from smap_core.engine.distributed import DaskBackend

        return DaskBackend(problem, scheduler=backend.address, local_workers=backend.workers)
    if backend.kind == "process":
        return LocalBackend(problem, make_evaluator(problem))
    return PoolBackend(problem, backend.workers)


# --- the process pool ----------------------------------------------------------------------

_WORKER_EVALUATOR: _Evaluator | None = None
_FAULT_ENV = "SMAP_FAULT_CRASH_TASK"
"""Fault injection for the tests: ``"TASK:FLAGFILE"`` makes the worker running task TASK
exit abruptly once (it creates FLAGFILE first; an existing FLAGFILE disarms it)."""
MAX_POOL_RESTARTS = 5
"""Consecutive pool breakdowns without a finished job before the run gives up."""
START_METHOD_ENV = "SMAP_START_METHOD"
"""Environment variable naming the pool's start method (``fork`` or ``spawn``)."""


def _init_worker(problem: SearchProblem, parent_pid: int | None = None) -> None:
    global _WORKER_EVALUATOR
    if parent_pid is not None:  # die with the parent, however it dies (smap_core.engine.lifetime)
        bind_to_parent(parent_pid)
    # Ctrl-C reaches the whole process group: the main process handles it and stops the pool.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a forked worker does not run its parent's handler
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _WORKER_EVALUATOR = make_evaluator(problem)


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


def _run_job(job):
    """Worker side: one work unit or finish job (``schedule.run_job``)."""
    _maybe_crash(job.task)
    return run_job(_WORKER_EVALUATOR.problem, job, _WORKER_EVALUATOR)


class PoolBackend:
    """Jobs on a process pool (``pool_context``); a broken pool is replaced (``drive`` requeues)."""

    lost = (BrokenProcessPool,)

    def __init__(self, problem: SearchProblem, workers: int):
        self.problem, self.slots, self.restarts = problem, int(workers), 0
        self._exiting: list = []
        """The workers of a closed pool, until ``join``."""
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
        """Stop the pool. After a run that went well its workers exit while the caller goes
        on (it assembles the map meanwhile; ``join`` waits for them); else they are killed."""
        if ok:
            self._exiting = list((getattr(self.pool, "_processes", None) or {}).values())
            self.pool.shutdown(wait=False)
        else:
            _kill_pool(self.pool)

    def join(self) -> None:
        """Wait until the workers of a closed pool have exited."""
        for proc in self._exiting:
            proc.join(timeout=30)
        self._exiting = []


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
