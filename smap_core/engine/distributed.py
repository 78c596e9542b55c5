"""A Dask distributed backend: the same jobs, the same deterministic map, on a cluster.

``DaskBackend(problem, scheduler="tcp://HOST:PORT")`` connects to a running scheduler;
``local_workers=N`` starts a ``LocalCluster`` of N single-threaded worker processes
instead (``backend.open_backend`` makes it for ``Backend("dask", ...)``: ``compute_map``'s
``backend="tcp://HOST:PORT"`` or ``backend="dask:N"``). The problem is scattered once to every worker; each job (a work unit or a
task's finish job, ``smap_core.engine.schedule``) is one Dask task run with an evaluator
cached per worker process, exactly as the process pool does, so the map is identical box
for box. Dask retries a job whose worker died (``retries``). See docs/distributed.md for
the commands that start a scheduler and workers on several machines.
"""

from __future__ import annotations

import hashlib
import os
import pickle

from smap_core.errors import SmapError
from smap_core.engine.lifetime import bind_to_parent, parent_token
from smap_core.engine.schedule import run_job
from smap_core.engine.search import SearchProblem, _Evaluator, make_evaluator

CONNECT_TIMEOUT_S = 10.0
"""Seconds to wait for a scheduler before failing."""
RETRIES = 3
"""Resubmissions of a task whose worker died."""

_EVALUATORS: dict[str, _Evaluator] = {}
_OWNER_ENV = "SMAP_LOCAL_CLUSTER_OWNER"
"""Pid of the process that started a ``LocalCluster``, in its workers' environment."""


def _dask_task(key: str, problem: SearchProblem, job):
    """Worker side: one job, with this process's cached evaluator for ``problem``."""
    ev = _EVALUATORS.get(key)
    if ev is None:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        _bind_local_worker()
        _EVALUATORS.clear()
        ev = _EVALUATORS[key] = make_evaluator(problem)
    return run_job(problem, job, ev)


def _bind_local_worker() -> None:
    """A ``LocalCluster`` worker dies with the process that started the cluster.

    Dask's own guard (a pipe watched by a thread) needs the GIL, which a long kernel may
    hold; ``bind_to_parent`` adds the kernel's parent-death signal (the nanny spawns
    workers from the cluster's event-loop thread, which lives as long as the cluster).
    Only where the worker's parent is that process: a remote worker is left alone.
    """
    owner = os.environ.get(_OWNER_ENV, "")
    if owner.isdigit() and int(owner) == os.getppid():
        bind_to_parent(int(owner))


def connect(scheduler: str | None = None, local_workers: int | None = None, timeout: float = CONNECT_TIMEOUT_S):
    """A ``distributed.Client`` (and the ``LocalCluster`` it owns, or None)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - optional dependency
        raise SmapError("the Dask backend needs the 'distributed' package (pip install 'dask[distributed]')") from None
    if local_workers is not None:
        cluster = LocalCluster(n_workers=int(local_workers), threads_per_worker=1, processes=True, dashboard_address=None,
                               env={"OMP_NUM_THREADS": "1", _OWNER_ENV: str(parent_token())}, silence_logs=40)
        return Client(cluster), cluster
    _probe(scheduler, timeout)
    try:
        client = Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        raise SmapError(f"no Dask scheduler answers at {scheduler} (waited {timeout:g} s: {type(exc).__name__})") from None
    except ValueError as exc:
        raise SmapError(f"bad Dask scheduler address {scheduler!r}: {exc}".splitlines()[0]) from None
    return client, None


def _probe(address: str, timeout: float) -> None:
    """Fail at once where nothing listens at a ``tcp://HOST:PORT`` address (Dask would retry)."""
    import socket
    from urllib.parse import urlsplit

    if not isinstance(address, str) or not address.startswith("tcp://"):
        return
    try:
        parts = urlsplit(address)
        host, port = parts.hostname, parts.port
    except ValueError:
        raise SmapError(f"bad Dask scheduler address {address!r}: expected tcp://HOST:PORT") from None
    if not host or not port:
        raise SmapError(f"bad Dask scheduler address {address!r}: expected tcp://HOST:PORT")
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        raise SmapError(f"no Dask scheduler answers at {address} ({exc.strerror or type(exc).__name__})") from None


class DaskBackend:
    """Jobs on a Dask cluster (``schedule.drive``'s backend); Dask itself retries lost jobs."""

    lost = ()

    def __init__(self, problem: SearchProblem, *, scheduler: str | None = None, local_workers: int | None = None):
        self.client, self.cluster = connect(scheduler, local_workers)
        try:
            self.key = hashlib.sha256(pickle.dumps(problem)).hexdigest()[:16]
            [self.problem] = self.client.scatter([problem], broadcast=True, hash=False)
            self.slots = max(1, sum(self.client.nthreads().values()))
        except BaseException:
            self.close(False)
            raise

    def submit(self, job):
        kind = "finish" if type(job).__name__ == "FinishJob" else "unit"
        name = "-".join(str(k) for k in (job.key if kind == "unit" else (job.task, job.part)))  # a task's parts: one key each
        return self.client.submit(_dask_task, self.key, self.problem, job, key=f"smap-{self.key}-{kind}-{name}", retries=RETRIES, pure=False)

    def wait(self, handles, timeout: float):
        from distributed import wait

        try:
            return wait(handles, timeout=max(timeout, 0.01), return_when="FIRST_COMPLETED").done
        except TimeoutError:
            return set()

    def result(self, handle):
        res = handle.result()
        handle.release()
        return res

    def close(self, ok: bool = True) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def join(self) -> None:
        """Nothing to wait for: ``close`` waited for the cluster."""
