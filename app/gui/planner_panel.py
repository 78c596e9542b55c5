"""The planner, compute and map-file panels of a session.

* ``PlannerPanel``: the paper's planner (``smap_core.maps.planner.plan``, Section IV-C) from the
  current sliders, and the manipulability baseline (``plan_manipulability``, Fig. 4) with
  the same cost; both drawn as polylines in the map view, played back on the robot, and
  plotted (uPlot) as distance and det J* against the iteration (sigma_min J* for a redundant
  arm, whose baseline steps are checked against the map: ``smap_core.maps.measure``).
* ``ComputePanel``: a map computation in a background process (``app.compute_job``, the
  job handling of ``app.job_panel.JobPanel``), with progress, ETA and cancel; the finished
  map replaces the session's map.
* ``MapFilePanel``: the list of maps (shipped, computed in this session, saved), open and
  save map files, and the Screenshot button (``app.map_list``).
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.job_panel import JobPanel
from app.maps import MapEntry
from app.state import format_vector, parse_vector
from smap_core.maps.measure import MANIPULABILITY, MEASURE, singularity_of

PLAN_COLOR = (20, 150, 220)
BASELINE_COLOR = (160, 60, 200)
CRITERIA = ("pc2", "pa2", "pj2", "cf", "tm", "ia", "pa1", "pa3")
"""The Compute panel's choices for a square J* (the engine's default first)."""
RANK_CRITERIA = ("pr2", "pr1", "fr")
"""Its choices for a redundant arm (maps of rank J* < 6)."""


def _pad(values: np.ndarray, length: int) -> np.ndarray:
    """``values`` extended to ``length`` by repeating its last value (a stopped planner stays put)."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) == 0:
        return np.zeros(length)
    return np.concatenate([values, np.full(length - len(values), values[-1])])


class PlannerPanel:
    """Planner inputs, Run, results, playback and plots."""

    def __init__(self, session: Any):
        self.s = session
        gui = session.client.gui
        names = list(session.robot.joint_names)
        self.result = None
        self.baseline = None
        self._thread: threading.Thread | None = None
        self._play_stop = threading.Event()
        self.cost_kind = gui.add_dropdown("cost", options=["joint", "goal"], initial_value="joint",
                                          hint="joint: minimise q_I (the paper's gamma); goal: 1/2 |q - goal|^2")
        self.cost_joint = gui.add_dropdown("cost joint", options=names, initial_value=names[min(2, len(names) - 1)])
        self.goal = gui.add_text("goal (rad, comma-separated)", initial_value=format_vector(session.q, 3))
        goal_here = gui.add_button("goal = current configuration")
        goal_here.on_click(lambda _: setattr(self.goal, "value", format_vector(self.s.q, 4)))
        self.delta = gui.add_number("Delta [rad]", initial_value=0.03, min=0.0, step=0.005)
        self.beta_star = gui.add_number("beta*", initial_value=0.15, min=0.0, step=0.01)
        self.beta_min = gui.add_number("beta_min", initial_value=0.001, min=1e-6, step=0.001)
        self.beta_max = gui.add_number("beta_max", initial_value=0.25, min=1e-6, step=0.01)
        self.max_iter = gui.add_number("max iterations", initial_value=200, min=1, max=5000, step=1)
        with gui.add_folder("joint mask", expand_by_default=False):
            self.mask = [gui.add_checkbox(name, initial_value=True) for name in names]
        self.run_button = gui.add_button("Run planner", color="blue")
        self.run_button.on_click(lambda _: self.run())
        self.result_md = gui.add_markdown("Start: the current sliders.")
        self.step = gui.add_slider("playback step", min=0, max=1, step=1, initial_value=0, disabled=True)
        self.step.on_update(self._on_step)
        self.play_button = gui.add_button("Play", disabled=True)
        self.play_button.on_click(lambda _: self.play())
        empty = (np.zeros(2), np.zeros(2), np.zeros(2))
        series = ({"label": "iteration"}, {"label": "planner", "stroke": "rgb(20,150,220)", "width": 2},
                  {"label": "baseline", "stroke": "rgb(160,60,200)", "width": 2})
        self.plot_d = gui.add_uplot(empty, series, title="distance d_s vs iteration [rad]", aspect=1.6)
        self.notion = singularity_of(session.robot)
        """The robot's singularity notion (fixed for a session: every map it opens is for its robot)."""
        self.plot_det = gui.add_uplot(empty, series, title=f"{MEASURE[self.notion]} vs iteration", aspect=1.6)

    def options(self) -> dict[str, Any]:
        """The planner keywords from the panel; ValueError with a one-line message on bad input."""
        n = self.s.robot.n
        if self.cost_kind.value == "joint":
            cost = f"joint:{self.s.robot.joint_names.index(self.cost_joint.value) + 1}"
        else:
            cost = "goal:" + ",".join(repr(float(x)) for x in parse_vector(self.goal.value, n, "goal"))
        mask = np.array([c.value for c in self.mask], dtype=bool)
        if not mask.any():
            raise ValueError("the joint mask selects no joint")
        return dict(cost=cost, delta=float(self.delta.value), beta_star=float(self.beta_star.value),
                    beta_min=float(self.beta_min.value), beta_max=float(self.beta_max.value), mask=mask,
                    max_iter=int(self.max_iter.value))

    def run(self) -> None:
        """Run the planner and the baseline on a thread (the readouts stay live)."""
        if self._thread is not None and self._thread.is_alive():
            return
        self._play_stop.set()
        self.run_button.disabled = True
        self.result_md.content = "planning..."
        self._thread = threading.Thread(target=self._run, name="planner", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from smap_core.maps.measure import crossings, run_measure
        from smap_core.maps.planner import plan, plan_manipulability

        s = self.s
        try:
            opts = self.options()
            q0 = s.q.copy()
            smap = s.entry.smap
            s.entry.wait_ready()
            t0 = time.perf_counter()
            res = plan(smap, s.robot, q0, **opts)
            t_plan = time.perf_counter() - t0
            base_opts = {k: opts[k] for k in ("cost", "beta_min", "beta_max", "mask", "max_iter")}
            base = plan_manipulability(s.robot, q0, smap=smap, **base_opts)
            crosses = crossings(s.robot, base.iterates, smap=smap)
            self.result, self.baseline = res, base
            cross_at = int(np.argmax(crosses)) + 1 if crosses.any() else None
            if self.notion == "det":
                cross = (f"the baseline **crosses the singular surface** at step {cross_at}" if cross_at
                         else "the baseline does not cross det J* = 0")
            else:  # rank deficiency has no sign: the baseline's steps against the map's boxes
                cross = (f"the baseline **steps through the map** (rank J* < 6) at step {cross_at}" if cross_at
                         else "the baseline's steps meet no box of the map")
            self.result_md.content = (
                f"**planner**: {res.nit} steps, {res.status} ({res.message}); cost {res.costs[0]:.4f} -> "
                f"{res.costs[-1]:.4f}, min d_s {np.min(res.distances):.4f} rad, min certified clearance "
                f"{np.min(res.clearances[1:]) if len(res.clearances) > 1 else float('nan'):.4f} rad after the start; "
                f"{t_plan * 1e3:.0f} ms.\n\n"
                f"**baseline** ({MANIPULABILITY[self.notion]} >= "
                f"{base.extra.get('threshold', float('nan')):.3g}): {base.nit} steps, "
                f"cost -> {base.costs[-1]:.4f}; {cross}.")
            k = max(len(res.iterates), len(base.iterates))
            x = np.arange(k, dtype=np.float64)
            self.plot_d.data = (x, _pad(res.distances, k), _pad(base.distances, k))
            self.plot_det.data = (x, _pad(run_measure(res, self.notion), k), _pad(run_measure(base, self.notion), k))
            self.step.max = max(1, len(res.iterates) - 1)
            self.step.value = 0
            self.step.disabled = False
            self.play_button.disabled = len(res.iterates) < 2
            s.worker.submit("plan", self.redraw)
        except Exception as exc:  # SmapError and bad input: one line in the panel and a notification
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            self.result_md.content = f"planner: {msg}"
            s.notify("Planner", msg, color="red")
        finally:
            try:
                self.run_button.disabled = False
            except Exception:
                pass

    def redraw(self) -> None:
        """Draw the iterates in the map view (called on the session's worker)."""
        mv = self.s.map_view
        mv.set_plan("steps", None if self.result is None else self.result.iterates, PLAN_COLOR)
        mv.set_plan("baseline", None if self.baseline is None else self.baseline.iterates, BASELINE_COLOR)

    def clear(self) -> None:
        self.result = self.baseline = None
        self.step.disabled = True
        self.play_button.disabled = True
        self.s.worker.submit("plan", self.redraw)

    def _on_step(self, event: Any) -> None:
        if event.client is None or self.result is None:
            return
        self.show_step(int(event.target.value))

    def show_step(self, k: int) -> None:
        if self.result is None:
            return
        k = int(np.clip(k, 0, len(self.result.iterates) - 1))
        self.s.set_q(self.result.iterates[k])

    def play(self) -> None:
        """Play the robot back along the planner's iterates."""
        if self.result is None:
            return
        self._play_stop.clear()

        def loop() -> None:
            for k in range(len(self.result.iterates)):
                if self._play_stop.is_set() or self.s.closed:
                    return
                self.step.value = k
                self.show_step(k)
                time.sleep(0.12)

        threading.Thread(target=loop, name="playback", daemon=True).start()

    def stop(self) -> None:
        self._play_stop.set()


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

    def kwargs(self) -> dict[str, Any]:
        n = self.s.robot.n
        lo = parse_vector(self.lower.value, n, "lower")
        hi = parse_vector(self.upper.value, n, "upper")
        if np.any(lo > hi):
            raise ValueError("lower must not exceed upper")
        return dict(robot=self.s.robot.source, lower=lo, upper=hi, epsilon=float(self.epsilon.value),
                    initial_splits=int(self.splits.value), search_last=bool(self.search_last.value),
                    criterion=str(self.criterion.value), workers=int(self.workers.value))

    def start(self) -> None:
        if self.running:
            return
        try:
            kwargs = self.kwargs()
        except ValueError as exc:
            self.refuse(str(exc), "compute")
            return
        self.run(kwargs, "starting the computation process...")

    def finished(self, path: Path):
        entry = MapEntry.open(path, self.s.robot)
        entry.path, entry.name = None, f"computed map ({len(entry.smap):,} boxes)"
        seconds = float(entry.smap.stats.get("seconds", float("nan")))

        def apply() -> None:
            self.s.set_map(entry)
            self.s.notify("Compute", f"map computed: {len(entry.smap):,} boxes")

        return f"done: {len(entry.smap):,} boxes in {seconds:.1f} s; loaded into the view.", apply


class MapFilePanel:
    """The map list, open a map file from the server's disk, save the current map, screenshots."""

    def __init__(self, session: Any):
        from app.map_list import MapList

        self.s = session
        gui = session.client.gui
        self.info = gui.add_markdown("")
        self.list = MapList(session)
        self.path = gui.add_text("map file", initial_value=str(session.entry.path or ""))
        open_button = gui.add_button("Open")
        open_button.on_click(lambda _: self.s.worker.submit("open", self.open))
        self.save_path = gui.add_text("save as", initial_value="")
        save_button = gui.add_button("Save")
        save_button.on_click(lambda _: self.s.worker.submit("save", self.save))
        shot = gui.add_button("Screenshot", hint="save a PNG of the 3-D view (app.map_list.screenshot_dir)")
        shot.on_click(lambda _: threading.Thread(target=self.screenshot, name="screenshot", daemon=True).start())
        self.shot_md = gui.add_markdown("")
        self.last_screenshot: Path | None = None
        from app import refine_panel, review_panel  # Refine here, Export review: their own modules
        self.refine, self.review = refine_panel.RefinePanel(session), review_panel.ReviewPanel(session)

    def show(self, entry: MapEntry) -> None:
        self.info.content = entry.describe()
        self.list.refresh()
        if entry.path is not None:
            self.path.value = str(entry.path)

    def open(self) -> None:
        try:
            entry = self.s.explorer.open_map(self.path.value)
        except Exception as exc:  # SmapError: a missing, foreign or other-robot map
            self.s.notify("Open map", str(exc).splitlines()[0], color="red")
            return
        self.s.set_map(entry)
        self.s.notify("Open map", f"{entry.name}: {len(entry.smap):,} boxes")

    def save(self) -> None:
        target = self.save_path.value.strip()
        if not target:
            self.s.notify("Save map", "type a file name in 'save as'", color="red")
            return
        try:
            self.s.entry.smap.save(Path(target).expanduser())
        except Exception as exc:
            self.s.notify("Save map", str(exc).splitlines()[0], color="red")
            return
        saved = Path(target).expanduser().resolve()
        if saved not in self.list.saved:
            self.list.saved.append(saved)
        self.list.refresh()
        self.s.notify("Save map", f"saved {len(self.s.entry.smap):,} boxes to {target}")

    def screenshot(self) -> None:
        """Save the 3-D view as this browser renders it (a thread: the render waits for the client)."""
        from app.map_list import take_screenshot

        self.shot_md.content = "rendering..."
        try:
            path = take_screenshot(self.s.client)
        except Exception as exc:
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            self.shot_md.content = f"screenshot failed: {msg}"
            self.s.notify("Screenshot", msg, color="red")
            return
        self.last_screenshot = path
        self.shot_md.content = f"saved `{path}`"
        self.s.notify("Screenshot", f"saved {path}")
