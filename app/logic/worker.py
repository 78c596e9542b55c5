"""``LatestWorker``: a per-client thread that runs only the most recent request, so a dragged
slider never piles up work (no viser here)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class LatestWorker:
    """A thread that runs submitted jobs one at a time, dropping all but the latest pending one.

    ``submit(key, fn)`` replaces any pending job of the same ``key`` (e.g. "readout",
    "slice"); pending jobs of different keys run in submission order (the replaced job's key
    goes last: with one key per client, the clients take turns).  Exceptions are
    passed to ``on_error`` and never kill the thread.
    """

    def __init__(self, name: str = "latest-worker", on_error: Callable[[BaseException], None] | None = None):
        self._cond = threading.Condition()
        self._pending: dict[str, Callable[[], None]] = {}
        self._stopped = False
        self._busy = False
        self._on_error = on_error
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, key: str, fn: Callable[[], None]) -> None:
        with self._cond:
            if self._stopped:
                return
            self._pending.pop(key, None)
            self._pending[key] = fn  # re-insert: the latest goes last
            self._cond.notify()

    def discard(self, key: str) -> None:
        """Drop the pending job of ``key``, if any (a running one finishes)."""
        with self._cond:
            self._pending.pop(key, None)
            self._cond.notify_all()

    def pending(self, *keys: str) -> bool:
        """Whether a job of one of ``keys`` waits to run (a long job may give way to it)."""
        with self._cond:
            return any(k in self._pending for k in keys)

    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._pending and not self._stopped:
                    self._cond.wait()
                if self._stopped:
                    return
                key = next(iter(self._pending))
                fn = self._pending.pop(key)
                self._busy = True
            try:
                fn()
                fn = None  # hold no job between jobs: a departed client's session must be free to go
            except BaseException as exc:  # a bad request must not kill the worker
                fn = None
                if self._on_error is not None:
                    try:
                        self._on_error(exc)
                    except Exception:
                        pass
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()

    def idle(self, timeout: float = 5.0) -> bool:
        """Wait until nothing is pending or running; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._pending or self._busy:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    def stop(self) -> None:
        with self._cond:
            self._stopped = True
            self._pending.clear()
            self._cond.notify_all()


class DelayedJobs:
    """One thread that runs each job once its delay has passed, the latest per key.

    ``schedule(key, delay_s, fn)`` replaces the job waiting under ``key`` (a readout's "run
    the larger proof once the configuration has rested"); ``cancel(key)`` drops it. One
    thread for every client, instead of a timer thread per scheduled job (a dragged slider
    schedules one per move). Jobs should be quick: they run on this thread, one at a time
    (hand longer work to a worker). Exceptions go to ``on_error`` and never kill the thread.
    """

    def __init__(self, name: str = "delayed-jobs", on_error: Callable[[BaseException], None] | None = None):
        self._cond = threading.Condition()
        self._jobs: dict[str, tuple[float, Callable[[], None]]] = {}
        self._stopped = False
        self._on_error = on_error
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def schedule(self, key: str, delay_s: float, fn: Callable[[], None]) -> None:
        with self._cond:
            if self._stopped:
                return
            self._jobs[key] = (time.monotonic() + float(delay_s), fn)
            self._cond.notify()

    def cancel(self, key: str) -> None:
        with self._cond:
            self._jobs.pop(key, None)

    def waiting(self, key: str) -> bool:
        with self._cond:
            return key in self._jobs

    def _loop(self) -> None:
        while True:
            with self._cond:
                while True:
                    if self._stopped:
                        return
                    now = time.monotonic()
                    due = [k for k, (t, _) in self._jobs.items() if t <= now]
                    if due:
                        key = min(due, key=lambda k: self._jobs[k][0])
                        fn = self._jobs.pop(key)[1]
                        break
                    wait = min((t for t, _ in self._jobs.values()), default=now + 3600.0) - now
                    self._cond.wait(max(wait, 0.0))
            try:
                fn()
            except BaseException as exc:
                if self._on_error is not None:
                    try:
                        self._on_error(exc)
                    except Exception:
                        pass
            fn = None  # hold no job between jobs

    def stop(self) -> None:
        with self._cond:
            self._stopped = True
            self._jobs.clear()
            self._cond.notify_all()
