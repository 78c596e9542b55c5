""""Refine here": a finer map of the sub-box around the current configuration, merged into the view.

The panel validates the request with ``smap_core.engine.refine.refine_request`` (the sub-box
``[q - W, q + W]`` on the map's searched joints, epsilon at most the map's), runs the fine
``compute_map`` in the explorer's background process (``app.jobs.compute_job.ComputeJob``, driven
by ``app.gui.job_panel.JobPanel``: progress, ETA, Cancel) and, when it ends, merges it into the
open map with ``finish_refinement`` (inside the sub-box the fine boxes replace the coarse
ones; the merged map records both provenances).  The view keeps its configuration, axes
and slice, which then shows the finer boxes.

While the job runs its boxes stream in: the job sends the boxes the engine stores, at most
every ``STREAM_INTERVAL_S`` seconds (``compute_map``'s ``on_boxes``; a work unit's leaves
first, then its task's merged and proven boxes in their place), and the map view draws them
in the current slice in their own colours (``/map/stream``), the coarse map's boxes clipped
to the outside of the sub-box, as the merge will clip them.  When the job ends the merged
map replaces both; a cancel or an error removes the streamed boxes.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.gui.job_panel import JobPanel, one_line
from app.jobs.compute_job import STREAM_INTERVAL_S, BoxBatch, StreamedBoxes
from app.logic.maps import MapEntry
from app.scene.map_view import Stream
from smap_core.engine.refine import finish_refinement, refine_request
from smap_core.maps.smap import load_map

DEFAULT_HALF_WIDTH = 0.15
"""W, rad: a sub-box a few boxes wide for a whole-robot map at epsilon 0.2."""
DEFAULT_EPSILON = 0.05


def default_epsilon(map_epsilon: float) -> float:
    """The panel's epsilon: 0.05 rad, or half the map's when that is finer."""
    if not np.isfinite(map_epsilon) or map_epsilon <= 0:
        return DEFAULT_EPSILON
    return float(min(DEFAULT_EPSILON, 0.5 * map_epsilon))


class RefinePanel(JobPanel):
    """W, epsilon, workers; "Refine here" / Cancel; progress; streamed boxes; the merged map replaces the view's."""

    title = "Refine"
    failed = "refine failed"
    cancelled = "refinement cancelled"
    cancelled_note = "refinement cancelled"
    progress_prefix = "refining: "

    def __init__(self, session: Any):
        super().__init__(session)
        gui = session.client.gui
        self.request = None
        self.around: np.ndarray | None = None
        """The sub-box's centre a box or a rectangle selection set (``set_region``); None: the configuration."""
        self._base: Any = None
        self._merged: MapEntry | None = None
        """The merged map's entry, once this refinement's result is shown."""
        self.refined = 0
        """Refinements merged into the view by this panel."""
        self.streamed: StreamedBoxes | None = None
        """The running (or last) refinement's boxes so far."""
        self.events: list[tuple[str, float, int]] = []
        """The last refinement's messages in arrival order: ("boxes" | "done" | "error" | "cancel", time, boxes so far)."""
        self.stream_drawn: list[int] = []
        """Streamed boxes drawn in the slice, per drawing of the last refinement."""
        self._stream_lock = threading.Lock()
        with gui.add_folder("Refine here"):
            self.half_width = gui.add_number("half-width W [rad]", initial_value=DEFAULT_HALF_WIDTH, min=1e-4, step=0.01,
                                             hint="the sub-box is [q - W, q + W] on the map's searched joints")
            self.epsilon = gui.add_number("refine epsilon [rad]", initial_value=default_epsilon(session.entry.smap.epsilon),
                                          min=1e-4, step=0.005, hint="at most the map's epsilon")
            self.workers = gui.add_number("refine workers", initial_value=1, min=1, max=os.cpu_count() or 1, step=1)
            self.add_controls(gui, "Refine here", "Cancel refinement",
                              f"The boxes stream into the slice as they are found (every {STREAM_INTERVAL_S:g} s at most).",
                              start_hint="recompute the sub-box around the current configuration, finer, and merge it")

    def start(self, around: np.ndarray | None = None) -> None:
        """Validate and start the refinement around ``around`` (default: the region a box or a
        rectangle selection set, else the current configuration)."""
        if self.running:
            return
        s = self.s
        with s.lock:
            q = s.q.copy()
            smap = s.entry.smap
        if around is None and self.around is not None and self.around.shape == q.shape:
            around = self.around
        if around is not None:
            q = np.asarray(around, dtype=np.float64).copy()
        try:
            request = refine_request(smap, q, float(self.half_width.value), float(self.epsilon.value),
                                     workers=int(self.workers.value))
        except Exception as exc:  # SmapError: one line in the panel
            self.refuse(one_line(exc), "refine")
            return
        self.request, self._base, self._merged = request, smap, None
        self.streamed = StreamedBoxes(smap.n)
        self.events, self.stream_drawn = [], []
        self.run(request.map, str(request.backend), "starting the refinement process...", on_boxes=self._on_boxes)

    def set_region(self, around: np.ndarray | None, half_width: float | None = None) -> None:
        """The next refinement's sub-box: centred on ``around`` (None: the configuration), half-width W."""
        self.around = None if around is None else np.asarray(around, dtype=np.float64).copy()
        if half_width is not None and np.isfinite(half_width) and half_width > 0:
            self.half_width.value = float(half_width)

    def progress_text(self, p: Any) -> str:
        found = f"; {len(self.streamed):,} boxes found so far" if self.streamed is not None and len(self.streamed) else ""
        return super().progress_text(p) + found

    # ------------------------------------------------------------------ streaming
    def _on_boxes(self, batch: BoxBatch) -> None:
        """A batch of boxes from the job (its watcher thread): keep them, redraw them on the worker."""
        if self.s.closed:
            self.cancel()
            return
        with self._stream_lock:
            self.streamed.add(batch)
            self.events.append(("boxes", time.monotonic(), len(self.streamed)))
        self.s.worker.submit("refine-stream", self._draw_stream)

    def _draw_stream(self) -> None:
        """Draw the boxes so far in the current slice (on the session's worker)."""
        streamed, request, s = self.streamed, self.request, self.s
        if streamed is None or request is None:
            return
        # the map refined, or the merge of this refinement (the draw was queued before it, and
        # runs before the merged map's slice): draw; another map is shown: it keeps all its boxes
        if s.entry.smap is not self._base and s.entry is not self._merged:
            self._end_stream()
            return
        a = streamed.arrays
        mv = s.map_view
        first = mv.stream is None
        geo = mv.set_stream(Stream(a.lower, a.upper, a.status, request.lower, request.upper,
                                   np.asarray(self._base.searched)))
        self.stream_drawn.append(0 if geo is None else geo.total)
        if first:  # the map's slice now leaves the sub-box out: redraw it
            s._slice_key = None
            s.request_update(pose=False)

    def _end_stream(self) -> None:
        """Remove the streamed boxes (on the worker); the next slice drawing shows the whole map again."""
        if self.s.map_view.stream is not None:
            self.s.map_view.set_stream(None)
            self.s._slice_key = None
            self.s.request_update(pose=False)

    def _event(self, kind: str) -> None:
        with self._stream_lock:
            self.events.append((kind, time.monotonic(), len(self.streamed) if self.streamed is not None else 0))

    # ------------------------------------------------------------------ the job's ends
    def finished(self, path: Path):
        self._event("done")
        fine = load_map(path)
        base = self._base
        if self.s.entry.smap is not base:  # another map was opened meanwhile: merge into the one refined
            raise RuntimeError("the map changed while refining; refinement dropped")
        merged = finish_refinement(base, self.request, fine)
        name = self.s.entry.name.split(" (refined")[0]
        self.refined += 1
        entry = MapEntry.from_smap(merged, f"{name} (refined {self.refined}x, {len(merged):,} boxes)", None)
        text = (f"refined: {len(fine):,} boxes at epsilon {self.request.epsilon:g} rad in "
                f"{float(fine.stats.get('seconds', float('nan'))):.1f} s; the map now has {len(merged):,} boxes "
                f"({len(base):,} before). Save it in the Map tab.")

        def apply() -> None:
            self._merged = entry
            self.s.worker.submit("refine-end", self._end_stream)  # before the merged map's slice (submission order)
            self.s.set_map(entry, first=True)  # first=True: keep the configuration, axes and slice
            self.s.notify("Refine", f"merged {len(fine):,} finer boxes")

        return text, apply

    def _on_error(self, message: str) -> None:
        self._event("error")
        self.s.worker.submit("refine-end", self._end_stream)
        super()._on_error(message)

    def _on_cancel(self) -> None:
        self._event("cancel")
        self.s.worker.submit("refine-end", self._end_stream)
        super()._on_cancel()
