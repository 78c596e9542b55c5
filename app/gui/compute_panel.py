"""The Compute tab: a map computation in a background process (``app.jobs.compute_job``, the
job handling of ``app.gui.job_panel.JobPanel``), with progress, ETA and cancel; the finished
map replaces the session's map.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from app.gui.job_panel import JobPanel
from app.logic.maps import MapEntry
from app.logic.vectors import format_vector
from smap_core.cli.common import parse_vector
from smap_core.engine.request import MapRequest
from smap_core.errors import SmapError

CRITERIA = ("pc2r", "pj2r", "pc2", "pa2", "pj2", "cf", "tm", "ia", "pa1", "pa3")
"""The Compute panel's choices for a square J* (the engine's default first)."""
RANK_CRITERIA = ("pr2r", "pr2", "pr1", "fr")
"""Its choices for a redundant arm (maps of rank J* < 6)."""


class ComputePanel(JobPanel):
    """Region, epsilon, criterion, workers; Start/Cancel a background computation."""

    def __init__(self, session: Any):
        super().__init__(session)
        gui = session.client.gui
        smap = session.entry.smap
        self.lower = gui.add_text("lower (rad)", initial_value=format_vector(smap.search_lower, 4))
        self.upper = gui.add_text("upper (rad)", initial_value=format_vector(smap.search_upper, 4))
        from_slice = gui.add_button("Region from the slice window",
                                    hint="the three axes' ranges; the other searched joints at slice value +- half-thickness")
        from_slice.on_click(lambda _: self.region_from_slice())
        self.epsilon = gui.add_number("epsilon [rad]", initial_value=float(smap.epsilon) if np.isfinite(smap.epsilon) else 0.05,
                                      min=1e-4, step=0.005)
        self.splits = gui.add_number("initial splits (2^N boxes)", initial_value=4, min=0, max=20, step=1)
        choices = RANK_CRITERIA if session.robot.singularity == "rank" else CRITERIA
        self.criterion = gui.add_dropdown("criterion", options=list(choices), initial_value=choices[0])
        self.search_last = gui.add_checkbox("search the last joint", initial_value=bool(smap.searched[-1]))
        self.workers = gui.add_number("workers", initial_value=1, min=1, max=os.cpu_count() or 1, step=1)
        self.add_controls(gui, "Start computation", "Cancel", "idle")

    def region_from_slice(self) -> None:
        s = self.s
        smap = s.entry.smap
        lo, hi = smap.search_lower.copy(), smap.search_upper.copy()
        with s.lock:
            coords, values = s.slice.fixed(smap.searched)
            h = s.slice.half_thickness
        rlo, rhi = s.robot.lower, s.robot.upper
        lo[coords] = np.maximum(values - h, rlo[coords])
        hi[coords] = np.minimum(values + h, rhi[coords])
        self.lower.value = format_vector(lo, 4)
        self.upper.value = format_vector(hi, 4)

    def request(self) -> tuple[MapRequest, str]:
        """The panel's computation: its ``MapRequest`` and backend (``ValueError``/``SmapError`` on bad input)."""
        n = self.s.robot.n
        lo = parse_vector(self.lower.value, "lower", n)
        hi = parse_vector(self.upper.value, "upper", n)
        if np.any(lo > hi):
            raise ValueError("lower must not exceed upper")
        request = MapRequest(robot=self.s.robot.source, lower=lo, upper=hi, epsilon=float(self.epsilon.value),
                             initial_splits=int(self.splits.value), search_last=bool(self.search_last.value),
                             criterion=str(self.criterion.value))
        workers = int(self.workers.value)
        return request, ("process" if workers <= 1 else f"pool:{workers}")

    def start(self) -> None:
        if self.running:
            return
        try:
            request, backend = self.request()
        except (ValueError, SmapError) as exc:
            self.refuse(str(exc), "compute")
            return
        self.run(request, backend, "starting the computation process...")

    def finished(self, path: Path):
        entry = MapEntry.open(path, self.s.robot)
        entry.path, entry.name = None, f"computed map ({len(entry.smap):,} boxes)"
        seconds = float(entry.smap.stats.get("seconds", float("nan")))

        def apply() -> None:
            self.s.set_map(entry)
            self.s.notify("Compute", f"map computed: {len(entry.smap):,} boxes")

        return f"done: {len(entry.smap):,} boxes in {seconds:.1f} s; loaded into the view.", apply
