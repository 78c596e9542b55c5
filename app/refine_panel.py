""""Refine here": a finer map of the sub-box around the current configuration, merged into the view.

The panel validates the request with ``smap_core.engine.refine.refine_request`` (the sub-box
``[q - W, q + W]`` on the map's searched joints, epsilon at most the map's), runs the fine
``compute_map`` in the explorer's background process (``app.compute_job.ComputeJob``: progress,
ETA, Cancel) and, when it ends, merges it into the open map with ``finish_refinement`` (inside
the sub-box the fine boxes replace the coarse ones; the merged map records both provenances).
The view keeps its configuration, axes and slice, which then shows the finer boxes.

The job API reports progress only, not boxes: the boxes appear when the refinement ends,
not task by task.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from app.compute_job import ComputeJob, JobProgress
from app.maps import MapEntry

DEFAULT_HALF_WIDTH = 0.15
"""W, rad: a sub-box a few boxes wide for a whole-robot map at epsilon 0.2."""
DEFAULT_EPSILON = 0.05


def default_epsilon(map_epsilon: float) -> float:
    """The panel's epsilon: 0.05 rad, or half the map's when that is finer."""
    if not np.isfinite(map_epsilon) or map_epsilon <= 0:
        return DEFAULT_EPSILON
    return float(min(DEFAULT_EPSILON, 0.5 * map_epsilon))


class RefinePanel:
    """W, epsilon, workers; "Refine here" / Cancel; progress; the merged map replaces the view's."""

    def __init__(self, session: Any):
        self.s = session
        gui = session.client.gui
        self.job: ComputeJob | None = None
        self.request = None
        self._base: Any = None
        self.refined = 0
        """Refinements merged into the view by this panel."""
        with gui.add_folder("Refine here"):
            self.half_width = gui.add_number("half-width W [rad]", initial_value=DEFAULT_HALF_WIDTH, min=1e-4, step=0.01,
                                             hint="the sub-box is [q - W, q + W] on the map's searched joints")
            self.epsilon = gui.add_number("refine epsilon [rad]", initial_value=default_epsilon(session.entry.smap.epsilon),
                                          min=1e-4, step=0.005, hint="at most the map's epsilon")
            self.workers = gui.add_number("refine workers", initial_value=1, min=1, max=os.cpu_count() or 1, step=1)
            self.start_button = gui.add_button("Refine here", color="green",
                                               hint="recompute the sub-box around the current configuration, finer, and merge it")
            self.start_button.on_click(lambda _: self.start())
            self.cancel_button = gui.add_button("Cancel refinement", color="red", disabled=True)
            self.cancel_button.on_click(lambda _: self.cancel(notify=True))
            self.progress = gui.add_progress_bar(0.0, animated=False)
            self.status_md = gui.add_markdown("Boxes appear when the refinement ends (the job reports progress, not boxes).")

    def start(self) -> None:
        """Validate and start the refinement around the current configuration."""
        from smap_core.engine.refine import refine_request

        if self.job is not None and self.job.running:
            return
        s = self.s
        with s.lock:
            q = s.q.copy()
            smap = s.entry.smap
        try:
            request = refine_request(smap, q, float(self.half_width.value), float(self.epsilon.value),
                                     workers=int(self.workers.value))
        except Exception as exc:  # SmapError: one line in the panel
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            self.status_md.content = f"refine: {msg}"
            s.notify("Refine", msg, color="red")
            return
        self.request, self._base = request, smap
        self.start_button.disabled = True
        self.cancel_button.disabled = False
        self.progress.value = 0.0
        self.progress.animated = True
        self.status_md.content = "starting the refinement process..."
        self.job = ComputeJob(request.compute_kwargs, on_progress=self._on_progress, on_done=self._on_done,
                              on_error=self._on_error, on_cancel=self._on_cancel)

    def _on_progress(self, p: JobProgress) -> None:
        if self.s.closed:  # the client went away: stop computing for it
            self.cancel()
            return
        self.progress.value = 100.0 * p.fraction
        self.status_md.content = "refining: " + p.text()

    def _finish(self, text: str) -> None:
        if self.s.closed:
            return
        self.progress.animated = False
        self.start_button.disabled = False
        self.cancel_button.disabled = True
        self.status_md.content = text

    def _on_done(self, path: Path) -> None:
        from smap_core.engine.refine import finish_refinement
        from smap_core.maps.smap import load_map

        try:
            fine = load_map(path)
            base = self._base
            if self.s.entry.smap is not base:  # another map was opened meanwhile: merge into the one refined
                raise RuntimeError("the map changed while refining; refinement dropped")
            merged = finish_refinement(base, self.request, fine)
            name = self.s.entry.name.split(" (refined")[0]
            self.refined += 1
            entry = MapEntry.from_smap(merged, f"{name} (refined {self.refined}x, {len(merged):,} boxes)", None)
        except Exception as exc:
            self._on_error(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
            return
        finally:
            path.unlink(missing_ok=True)
        self.progress.value = 100.0
        self._finish(f"refined: {len(fine):,} boxes at epsilon {self.request.epsilon:g} rad in "
                     f"{float(fine.stats.get('seconds', float('nan'))):.1f} s; the map now has {len(merged):,} boxes "
                     f"({len(base):,} before). Save it in the Map tab.")
        if not self.s.closed:
            self.s.set_map(entry, first=True)  # first=True: keep the configuration, axes and slice
            self.s.notify("Refine", f"merged {len(fine):,} finer boxes")

    def _on_error(self, message: str) -> None:
        self._finish(f"refine failed: {message}")
        self.s.notify("Refine", message, color="red")

    def _on_cancel(self) -> None:
        self._finish("refinement cancelled")

    def cancel(self, notify: bool = False) -> None:
        job = self.job
        if job is not None and job.running:
            job.cancel()
            if notify:
                self.s.notify("Refine", "refinement cancelled")
