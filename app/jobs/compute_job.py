"""A map computation in a background process, with progress and cancel.

The explorer's web server never runs the engine itself: ``ComputeJob`` starts one
``spawn``-context process (a fresh interpreter, safe from a threaded server) that calls
``smap_core.engine.compute.compute_map`` -- which may start its own worker pool -- and sends its
``Progress`` records back through a queue; a job asked for its boxes (``on_boxes``) also
sends the boxes the engine stores as they are found (``compute_map``'s ``on_boxes``),
batched at most every ``stream_interval`` seconds, so the explorer can draw them while the
job runs.  The finished map is saved by the child to a temporary file, which the parent loads.  ``cancel`` sends SIGTERM: the child turns it into
``SystemExit``, so ``compute_map`` terminates its pool on the way out; a child that does
not exit within a second is killed. If the explorer's process dies without a word
(``SIGKILL``), the child and its pool see it and exit (``smap_core.engine.lifetime``).
"""

from __future__ import annotations

import atexit
import multiprocessing as mp
import os
import queue
import signal
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from smap_core.engine.compute import compute_map
from smap_core.engine.request import MapRequest
from smap_core.engine.lifetime import bind_to_parent


@dataclass(frozen=True)
class JobProgress:
    """What the progress bar shows."""

    fraction: float
    """Tasks done / tasks total, in [0, 1]."""
    boxes_evaluated: int
    boxes_stored: int
    certified_fraction: float
    elapsed: float
    eta: float
    """Seconds left, extrapolated from the tasks done (nan before the first one)."""

    def text(self) -> str:
        eta = f"{self.eta:.0f} s" if self.eta == self.eta else "..."
        return (f"{self.fraction:.0%} of tasks, {self.boxes_evaluated:,} boxes evaluated, "
                f"{self.boxes_stored:,} stored, certified {self.certified_fraction:.1%}, "
                f"{self.elapsed:.0f} s elapsed, ETA {eta}")


STREAM_INTERVAL_S = 0.5
"""Least seconds between two batches of streamed boxes (the view redraws once per batch)."""


@dataclass(frozen=True)
class BoxBatch:
    """Boxes a job stored since its last batch (``compute_map``'s ``StoredBoxes``, concatenated).

    Rows of a task's final boxes (``final``) replace the rows of that task's leaves sent
    before (``StreamedBoxes.add``); leaves of a task whose final boxes are in the same batch
    are left out.
    """

    lower: np.ndarray
    """Shape: (B, n)."""
    upper: np.ndarray
    """Shape: (B, n)."""
    status: np.ndarray
    """Shape: (B,) uint8."""
    task: np.ndarray
    """Shape: (B,) int64, the task each row belongs to."""
    final: np.ndarray
    """Shape: (B,) bool, True for a task's boxes as the map stores them."""

    @classmethod
    def of(cls, parts: list[Any], n: int) -> BoxBatch:
        """One batch from ``StoredBoxes`` records, in arrival order."""
        finished = {p.task for p in parts if p.final}
        parts = [p for p in parts if p.final or p.task not in finished]
        if not parts:
            return cls(np.zeros((0, n)), np.zeros((0, n)), np.zeros(0, np.uint8), np.zeros(0, np.int64), np.zeros(0, bool))
        rows = [len(p.status) for p in parts]
        return cls(np.concatenate([p.lower for p in parts]), np.concatenate([p.upper for p in parts]),
                   np.concatenate([p.status for p in parts]).astype(np.uint8),
                   np.repeat([p.task for p in parts], rows).astype(np.int64),
                   np.repeat([bool(p.final) for p in parts], rows))

    def __len__(self) -> int:
        return int(self.status.shape[0])


class StreamedBoxes:
    """The boxes a job has streamed so far: each task's leaves until its final boxes replace them."""

    def __init__(self, n: int):
        self.n = int(n)
        self.arrays = BoxBatch.of([], self.n)
        """All rows so far (one ``BoxBatch``, replaced as a whole: safe to read from another thread)."""
        self.batches = 0

    def add(self, batch: BoxBatch) -> None:
        a = self.arrays
        done = np.unique(batch.task[batch.final])
        keep = ~(np.isin(a.task, done) & ~a.final)
        self.arrays = BoxBatch(np.concatenate([a.lower[keep], batch.lower]), np.concatenate([a.upper[keep], batch.upper]),
                               np.concatenate([a.status[keep], batch.status]), np.concatenate([a.task[keep], batch.task]),
                               np.concatenate([a.final[keep], batch.final]))
        self.batches += 1

    def __len__(self) -> int:
        return len(self.arrays)


class _BoxSender:
    """Child side: ``StoredBoxes`` records buffered and put on the queue at most every ``interval`` seconds."""

    def __init__(self, q: Any, interval: float):
        self.q, self.interval = q, float(interval)
        self.parts: list[Any] = []
        self.last = -np.inf

    def __call__(self, boxes: Any) -> None:
        self.parts.append(boxes)
        if time.monotonic() - self.last >= self.interval:
            self.flush()

    def flush(self) -> None:
        if not self.parts:
            return
        b = BoxBatch.of(self.parts, self.parts[0].lower.shape[1])
        self.parts = []
        self.last = time.monotonic()
        if len(b):
            self.q.put(("boxes", (b.lower, b.upper, b.status, b.task, b.final)))


def _child(request: MapRequest, backend: str, out_path: str, q: Any, parent_pid: int | None = None,
           pdeathsig: bool = False, stream_interval: float | None = None) -> None:
    """The computation, in the child process; it exits when the explorer's process dies."""
    if parent_pid is not None:
        bind_to_parent(parent_pid, pdeathsig=pdeathsig)

    def on_term(signum, frame):  # SIGTERM -> SystemExit: compute_map stops its pool
        raise SystemExit(1)

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C in the terminal stops the server, which cancels us
    try:
        def progress(p: Any) -> None:
            q.put(("progress", (p.tasks_done, p.tasks_total, p.boxes_evaluated, p.boxes_stored,
                                p.certified_fraction, p.elapsed)))

        sender = _BoxSender(q, stream_interval) if stream_interval is not None else None
        smap = compute_map(request, backend=backend, progress=progress, on_boxes=sender)
        if sender is not None:
            sender.flush()  # every box reaches the parent before "done"
        smap.save(out_path)
        q.put(("done", out_path))
    except SystemExit:
        raise
    except BaseException as exc:  # reported to the UI as one line
        q.put(("error", f"{type(exc).__name__}: {exc}".splitlines()[0]))


_LIVE: set[ComputeJob] = set()
_LIVE_LOCK = threading.Lock()


@atexit.register
def _cancel_all() -> None:
    """At exit, stop the computations still running (multiprocessing would wait for them)."""
    with _LIVE_LOCK:
        jobs = list(_LIVE)
    for job in jobs:
        job.cancel()


class ComputeJob:
    """One background computation of ``request`` (a ``MapRequest``) on ``backend`` (a
    ``Backend`` string: ``"process"``, ``"pool:N"``). Callbacks run on the job's watcher thread.

    ``on_progress(JobProgress)``, ``on_boxes(BoxBatch)`` (optional: the boxes found since
    the last batch, at most every ``stream_interval`` seconds, all of them before
    ``on_done``), ``on_done(path)`` (the saved map, a temporary file the caller owns),
    ``on_error(message)``, ``on_cancel()``: exactly one of the last three is called once.
    """

    def __init__(self, request: MapRequest, backend: str = "process", *, on_progress: Callable[[JobProgress], None],
                 on_done: Callable[[Path], None], on_error: Callable[[str], None],
                 on_cancel: Callable[[], None] | None = None, folder: str | None = None,
                 on_boxes: Callable[[BoxBatch], None] | None = None, stream_interval: float = STREAM_INTERVAL_S):
        ctx = mp.get_context("spawn")
        fd, out = tempfile.mkstemp(prefix="smap-explorer-", suffix=".h5", dir=folder)
        os.close(fd)
        os.unlink(out)  # the child writes it atomically
        self.path = Path(out)
        self._queue = ctx.Queue()
        # not a daemon: daemonic processes may not start the engine's worker pool
        # the kernel's parent-death signal follows the starting *thread*: armed only when that
        # is the main thread (a UI callback thread may end before the job does)
        pdeathsig = threading.current_thread() is threading.main_thread()
        interval = None if on_boxes is None else float(stream_interval)
        self._proc = ctx.Process(target=_child, args=(request, str(backend), out, self._queue, os.getpid(), pdeathsig, interval),
                                 daemon=False, name="smap-compute")
        self._cancelled = threading.Event()
        self._on = (on_progress, on_done, on_error, on_cancel)
        self._on_boxes = on_boxes
        self._proc.start()
        with _LIVE_LOCK:
            _LIVE.add(self)
        self._watcher = threading.Thread(target=self._watch, name="smap-compute-watch", daemon=True)
        self._watcher.start()

    @property
    def running(self) -> bool:
        return self._watcher.is_alive()

    @property
    def pid(self) -> int | None:
        return self._proc.pid

    def _watch(self) -> None:
        on_progress, on_done, on_error, on_cancel = self._on
        outcome: tuple[str, Any] | None = None
        while outcome is None:
            try:
                kind, payload = self._queue.get(timeout=0.1)
            except queue.Empty:
                if self._cancelled.is_set():
                    outcome = ("cancel", None)
                elif not self._proc.is_alive():
                    try:  # the last message may still be in the pipe
                        kind, payload = self._queue.get(timeout=0.5)
                    except queue.Empty:
                        code = self._proc.exitcode
                        outcome = ("error", f"the computation process exited with status {code}")
                        continue
                else:
                    continue
            if outcome is not None:
                break
            if self._cancelled.is_set():
                outcome = ("cancel", None)
            elif kind == "progress":
                done, total, evaluated, stored, certified, elapsed = payload
                frac = done / total if total else 0.0
                eta = elapsed * (total - done) / done if done else float("nan")
                _safe(on_progress, JobProgress(frac, evaluated, stored, certified, elapsed, eta))
            elif kind == "boxes":
                _safe(self._on_boxes, BoxBatch(*payload))
            else:
                outcome = (kind, payload)
        self._proc.join(timeout=2.0)
        if self._proc.is_alive():  # stuck on its way out (cancel() may still be waiting): not running means gone
            self._proc.kill()
            self._proc.join(timeout=5.0)
        with _LIVE_LOCK:
            _LIVE.discard(self)
        kind, payload = outcome
        if kind == "done":
            _safe(on_done, Path(payload))
        elif kind == "error":
            _safe(on_error, str(payload))
        elif on_cancel is not None:
            _safe(on_cancel)

    def cancel(self, timeout: float = 1.0) -> None:
        """Stop the computation (SIGTERM, then SIGKILL after ``timeout``); returns when it is gone."""
        self._cancelled.set()
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(timeout)
        if threading.current_thread() is not self._watcher:
            self._watcher.join(timeout=2.0)
        try:
            self.path.unlink(missing_ok=True)
        except OSError:
            pass

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the job to end; False on timeout."""
        self._watcher.join(timeout)
        return not self._watcher.is_alive()


def _safe(fn: Callable[..., None] | None, *args: Any) -> None:
    if fn is None:
        return
    try:
        fn(*args)
    except Exception:  # a UI callback failing (client gone) must not kill the watcher
        pass


def wait_until(pred: Callable[[], bool], timeout: float, step: float = 0.05) -> bool:
    """Poll ``pred`` until it holds or ``timeout`` seconds pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return pred()
