"""A Dask distributed backend: the same tasks, the same deterministic map, on a cluster.

``dask_results(problem, tasks, scheduler="tcp://HOST:PORT")`` connects to a running
scheduler; ``local_workers=N`` starts a ``LocalCluster`` of N single-threaded worker
processes instead. The problem is scattered once to every worker; each task is one Dask
task calling ``search_task`` (``smap_core.engine.search``) with an evaluator cached per worker
process, exactly as the process pool does, so the map is identical box for box. Dask
retries a task whose worker died (``retries``). See docs/distributed.md for the commands
that start a scheduler and workers on several machines.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import pickle
from collections.abc import Iterable, Iterator

from smap_core.errors import SmapError
from smap_core.engine.lifetime import bind_to_parent, parent_token
from smap_core.engine.search import SearchProblem, TaskResult, _Evaluator, make_evaluator, search_task

CONNECT_TIMEOUT_S = 10.0
"""Seconds to wait for a scheduler before failing."""
RETRIES = 3
"""Resubmissions of a task whose worker died."""
WINDOW_PER_WORKER = 4
"""Tasks in flight per worker thread: enough to keep workers busy, results stream back."""

_EVALUATORS: dict[str, _Evaluator] = {}
_OWNER_ENV = "SMAP_LOCAL_CLUSTER_OWNER"
"""Pid of the process that started a ``LocalCluster``, in its workers' environment."""


def _dask_task(key: str, problem: SearchProblem, task: int) -> TaskResult:
    """Worker side: one task, with this process's cached evaluator for ``problem``."""
    ev = _EVALUATORS.get(key)
    if ev is None:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        _bind_local_worker()
        _EVALUATORS.clear()
        ev = _EVALUATORS[key] = make_evaluator(problem)
    return search_task(problem, task, ev)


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


def dask_results(problem: SearchProblem, tasks: Iterable[int], *, scheduler: str | None = None, local_workers: int | None = None) -> Iterator[TaskResult]:
    """Results of ``tasks`` as they finish on a Dask cluster (a sliding window of futures)."""
    from distributed import as_completed

    tasks = list(tasks)
    if not tasks:
        return
    client, cluster = connect(scheduler, local_workers)
    try:
        key = hashlib.sha256(pickle.dumps(problem)).hexdigest()[:16]
        [prob] = client.scatter([problem], broadcast=True, hash=False)
        threads = max(1, sum(client.nthreads().values()))
        window = WINDOW_PER_WORKER * threads
        it = iter(tasks)

        def submit(t: int):
            return client.submit(_dask_task, key, prob, t, key=f"smap-task-{key}-{t}", retries=RETRIES, pure=False)

        running = as_completed([submit(t) for t in itertools.islice(it, window)])
        for fut in running:
            res = fut.result()
            fut.release()
            nxt = next(it, None)
            if nxt is not None:
                running.add(submit(nxt))
            yield res
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
