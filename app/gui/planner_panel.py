"""The Planner tab: the paper's planner (``smap_core.maps.planner.plan``, Section IV-C) from the
current sliders, and the manipulability baseline (``plan_manipulability``, Fig. 4) with the
same cost, both run by ``app.logic.plans.compare_plans``; both drawn as polylines in the map
view, played back on the robot, and plotted (uPlot) as distance and det J* against the
iteration (sigma_min J* for a redundant arm, whose baseline steps are checked against the
map: ``smap_core.maps.measure``).
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from app.gui.path_panel import PathCertifier
from app.logic.plans import compare_plans
from app.logic.vectors import format_vector
from smap_core.cli.common import parse_vector
from smap_core.maps.measure import MANIPULABILITY, MEASURE, run_measure, singularity_of
from smap_core.maps.palette import BASELINE_RGB, PLAN_RGB, css_color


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
        self.certifier = PathCertifier(session, "plan", lambda: None if self.result is None else self.result.iterates,
                                       label="Certify path (planner's result)")
        empty = (np.zeros(2), np.zeros(2), np.zeros(2))
        series = ({"label": "iteration"}, {"label": "planner", "stroke": css_color(PLAN_RGB), "width": 2},
                  {"label": "baseline", "stroke": css_color(BASELINE_RGB), "width": 2})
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
            cost = "goal:" + ",".join(repr(float(x)) for x in parse_vector(self.goal.value, "goal", n))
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
        s = self.s
        try:
            opts = self.options()
            q0 = s.q.copy()
            smap = s.entry.smap
            s.entry.wait_ready()
            runs = compare_plans(smap, s.robot, q0, opts)
            res, base, t_plan = runs.result, runs.baseline, runs.plan_seconds
            self.result, self.baseline = res, base
            self.certifier.clear()
            cross_at = runs.first_crossing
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
        mv.set_plan("steps", None if self.result is None else self.result.iterates, PLAN_RGB)
        mv.set_plan("baseline", None if self.baseline is None else self.baseline.iterates, BASELINE_RGB)
        self.certifier.redraw()

    def clear(self) -> None:
        self.result = self.baseline = None
        self.certifier.verdict = None
        self.certifier.md.content = ""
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
