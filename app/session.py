"""One connected browser: its GUI, its scene and its state (sliders, slice, planner, jobs).

Callbacks stay short: they update the state under the session's lock and hand the work
to the session's ``LatestWorker`` (``"pose"``: robot, marker, readout; ``"slice"``: the
map view), so a dragged slider never piles up requests.  Callbacks fired by the server
assigning a value (``event.client is None``) are ignored: the code that assigns also
updates the state.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

import numpy as np

from app.gui.box_panel import BoxPanel
from app.gui.compute_panel import ComputePanel
from app.gui.gizmo import GizmoPanel
from app.gui.map_panel import MapFilePanel
from app.gui.planner_panel import PlannerPanel
from app.gui.readout_panel import ReadoutPanel
from app.gui.slice_panel import SlicePanel
from app.latency import probe_for
from app.logic.configuration import joint_bounds, start_configuration
from app.logic.maps import MapEntry
from app.logic.pose import BasePose, integrate_base
from app.logic.readout import readout
from app.logic.slice_state import SliceState, default_axes
from app.logic.slicing import ViewFrame
from app.logic.worker import LatestWorker
from app.scene.map_view import MapView
from app.scene.robot_view import RobotView


SCENE_MIN_INTERVAL_S = 0.1
"""[s] Under load (a newer pose waiting), the scene is drawn at least this often (``Session._update_pose``)."""

SCENE_REVEAL_S = 1.0
"""[s] The scene (robot, map view, gizmo, grid) is hidden when a session starts and shown this
long after its first readout was sent, and the map view's axes, labels and first slice are
drawn then: the page draws the panel and its numbers first. A browser without a GPU
compiles the scene's shaders on the first frame that shows them, which holds that frame
(the panel's first paint with it) for about 0.6 s, and the map view's labels and boxes
add about 0.2 s more to the page's first work."""


class Session:
    """The explorer for one client."""

    def __init__(self, client: Any, explorer: Any, entry: MapEntry):
        self.created = time.perf_counter()
        self.first_readout_at: float | None = None
        """``time.perf_counter()`` at the session's start and when its first readout was sent."""
        self.client = client
        self.explorer = explorer
        self.robot = explorer.robot
        self.lock = threading.RLock()
        self.closed = False
        self.timings: dict[str, deque] = {"pose": deque(maxlen=200), "slice": deque(maxlen=200),
                                          "latency": deque(maxlen=5000)}
        """Seconds per job; ``latency``: from a GUI message's arrival to the readout it caused being sent."""
        self.probe = probe_for(explorer.server)
        self._unserved: float | None = None
        """Arrival time of the oldest GUI update not yet answered by a readout."""
        self.computed: list[MapEntry] = []
        """Maps computed in this session (listed in the Map tab)."""
        self.worker_errors: list[str] = []
        self.worker = LatestWorker(f"session-{client.client_id}", on_error=self._worker_error)
        self.entry = entry
        self.q = start_configuration(self.robot, entry.smap, distances=entry.ready)
        self.q_drawn = self.q.copy()
        self.base = BasePose()
        self.floating = False
        self.slice = SliceState(default_axes(entry.smap, self.robot.n), self.q.copy())
        self._slice_key: tuple | None = None
        self.last_readout = None
        self._scene_drawn = 0.0
        """``time.perf_counter()`` when the pose job last drew the scene."""

        self.robot_view = RobotView(client, self.robot, visual=explorer.visual)
        self.map_view = MapView(client)
        self.grid = client.scene.add_grid("/grid", width=6.0, height=6.0, position=(0.8, 0.0, -0.6),
                                          cell_color=(220, 220, 225), section_color=(190, 190, 200))
        self._build_gui()
        self.scene_roots = [self.robot_view.base, self.map_view.root, self.gizmo.handle, self.grid]
        """The scene's top nodes: hidden until ``SCENE_REVEAL_S`` after the first readout."""
        for node in self.scene_roots:
            node.visible = False
        self.set_map(entry, first=True)
        self.built_at = time.perf_counter()

    # ------------------------------------------------------------------ GUI
    def _build_gui(self) -> None:
        gui = self.client.gui
        robot = self.robot
        tabs = gui.add_tab_group()
        explore = tabs.add_tab("Explore")
        with explore:
            with gui.add_folder("Joints"):
                lo, hi = joint_bounds(robot, self.entry.smap)
                self.joint_sliders = []
                for i, name in enumerate(robot.joint_names):
                    s = gui.add_slider(name, min=float(lo[i]), max=float(hi[i]), step=0.001,
                                       initial_value=float(np.clip(self.q[i], lo[i], hi[i])))
                    s.on_update(self._joint_callback(i))
                    self.joint_sliders.append(s)
                self.floating_box = gui.add_checkbox("Free-floating", initial_value=False,
                                                     hint="Moving joints moves the spacecraft (momentum conservation, eq. 6)")
                self.floating_box.on_update(self._on_floating)
                reset = gui.add_button("Reset spacecraft pose")
                reset.on_click(lambda _: self._reset_base())
                home = gui.add_button("Reset joints")
                home.on_click(lambda _: self.set_q(start_configuration(self.robot, self.entry.smap, distances=self.entry.ready)))
            with gui.add_folder("Readout"):
                self.readout = ReadoutPanel(self)
                self.readout_md = self.readout.md
            with gui.add_folder("Inspect a box"):
                self.inspector = BoxPanel(self)
            with gui.add_folder("Drag the end effector"):
                self.gizmo = GizmoPanel(self)
            with gui.add_folder("Map slice"):
                self.slice_panel = SlicePanel(self)
                self.axis_dropdowns, self.slice_sliders = self.slice_panel.axis_dropdowns, self.slice_panel.sliders
                self.slice_md = self.slice_panel.md
        with tabs.add_tab("Planner"):
            self.planner = PlannerPanel(self)
        with tabs.add_tab("Compute"):
            self.compute = ComputePanel(self)
        with tabs.add_tab("Map"):
            self.map_file = MapFilePanel(self)

    def _joint_callback(self, i: int):
        def cb(event: Any) -> None:
            if event.client is None:
                return
            self._mark_arrival()
            with self.lock:
                self.q[i] = float(event.target.value)
                if self.slice.follow_joints and i not in self.slice.axes and self.entry.smap.searched[i]:
                    self.slice.values[i] = self.q[i]
                    self._set_silently(self.slice_sliders[i], self.q[i])
            self.request_update()
        return cb

    def _mark_arrival(self) -> None:
        """Note when the GUI message being handled reached the server (for the latency timings)."""
        t = self.probe.arrival(self.client.client_id)
        with self.lock:
            if self._unserved is None:
                self._unserved = t

    def _on_floating(self, event: Any) -> None:
        with self.lock:
            self.floating = bool(event.target.value)

    def _reset_base(self) -> None:
        with self.lock:
            self.base = BasePose()
        self.request_update(pose=True)

    @staticmethod
    def _set_silently(handle: Any, value: Any) -> None:
        """Assign a GUI value (its callbacks see ``event.client is None`` and return)."""
        try:
            handle.value = value
        except Exception:
            pass

    # ------------------------------------------------------------------ state changes
    def set_q(self, q: np.ndarray, *, integrate: bool = True) -> None:
        """Move the configuration (sliders, slice if following, robot) from code."""
        lo, hi = joint_bounds(self.robot, self.entry.smap)
        q = np.clip(np.asarray(q, dtype=np.float64), lo, hi)
        with self.lock:
            self.q = q.copy()
            for i, s in enumerate(self.joint_sliders):
                self._set_silently(s, float(q[i]))
            if self.slice.follow_joints:
                self._sync_slice_to_q()
        self.request_update()

    def apply_drag(self, q: np.ndarray, base: BasePose) -> None:
        """The gizmo moved the robot to ``q`` with the spacecraft at ``base`` (on the worker): redraw now."""
        with self.lock:
            self.q = np.asarray(q, dtype=np.float64).copy()
            self.q_drawn = self.q.copy()  # the base was integrated along the chase already
            self.base = base.copy()
            for i, s in enumerate(self.joint_sliders):
                self._set_silently(s, float(self.q[i]))
            if self.slice.follow_joints:
                self._sync_slice_to_q()
        self._update_pose()
        self.worker.submit("slice", self._update_slice)

    def _sync_slice_to_q(self) -> None:
        searched = self.entry.smap.searched
        for i in range(self.robot.n):
            if searched[i] and i not in self.slice.axes:
                self.slice.values[i] = self.q[i]
                self._set_silently(self.slice_sliders[i], float(self.q[i]))

    def set_map(self, entry: MapEntry, *, first: bool = False) -> None:
        """Show another map (opened or computed): sliders, frame, slice, planner plots."""
        with self.lock:
            self.entry = entry
            if entry.path is None and all(e is not entry for e in self.computed):
                self.computed.append(entry)  # a map computed in this session: listed in the Map tab
            smap = entry.smap
            lo, hi = joint_bounds(self.robot, smap)
            for i, s in enumerate(self.joint_sliders):
                s.min, s.max = float(lo[i]), float(max(hi[i], lo[i] + 1e-6))  # a held joint keeps a usable slider
            if not first:
                self.q = start_configuration(self.robot, smap, distances=entry.ready)
                self.q_drawn = self.q.copy()
                self.slice.axes = default_axes(smap, self.robot.n)
                for k, d in enumerate(self.axis_dropdowns):
                    self._set_silently(d, self.robot.joint_names[self.slice.axes[k]])
            for i, s in enumerate(self.joint_sliders):
                self._set_silently(s, float(self.q[i]))
            for i, s in enumerate(self.slice_sliders):
                s.min = float(smap.search_lower[i])
                s.max = float(max(smap.search_upper[i], smap.search_lower[i] + 1e-6))
                s.disabled = not bool(smap.searched[i])
                self.slice.values[i] = float(np.clip(self.q[i], s.min, s.max))
                self._set_silently(s, self.slice.values[i])
            self._slice_key = None
        if first:  # the readout first; the map view's frame and slice when the scene is shown (reveal_scene)
            self.worker.submit("pose", self._update_pose)
        else:
            self.worker.submit("frame", self._update_frame)
            self.request_update()
        self.map_file.show(entry)
        self.planner.clear()

    def request_update(self, *, pose: bool = True) -> None:
        """Queue the readout/robot update and the slice update (latest request wins)."""
        if self.closed:
            return
        if pose:
            self.worker.submit("pose", self._update_pose)
        self.worker.submit("slice", self._update_slice)

    # ------------------------------------------------------------------ worker jobs
    def _update_frame(self) -> None:
        axes = self.slice.axes
        smap = self.entry.smap
        frame = ViewFrame.of(smap.search_lower, smap.search_upper, axes)
        names = tuple(self.robot.joint_names[a] for a in axes)
        self.map_view.set_frame(frame, names)  # type: ignore[arg-type]
        for i, s in enumerate(self.slice_sliders):
            s.visible = i not in axes
        self._slice_key = None
        self.planner.redraw()
        self.readout.draw_ball()
        self.gizmo.certifier.redraw()

    def _update_slice(self) -> None:
        if self.map_view.frame is None:
            self._update_frame()
        with self.lock:
            entry, axes = self.entry, self.slice.axes
            coords, values = self.slice.fixed(entry.smap.searched)
            h = self.slice.half_thickness
        key = (id(entry), axes, tuple(np.round(values, 12)), h, self.map_view.max_cubes)
        if key == self._slice_key:
            return
        t0 = time.perf_counter()
        geo = self.map_view.show_slice(entry.index, entry.smap.status, coords, values, h)
        dt = time.perf_counter() - t0
        self.timings["slice"].append(dt)
        self._slice_key = key
        counts = geo.counts()
        self.slice_md.content = (
            f"{geo.total:,} of {len(entry.smap):,} boxes meet the slice; {len(geo):,} distinct on these axes "
            f"({counts[2]:,} proven, {counts[1]:,} heuristic, {counts[0]:,} undecided), drawn as "
            f"**{self.map_view.drawing}** in {dt * 1e3:.1f} ms.")
        self._draw_marker()

    def _update_pose(self) -> None:
        """The readout first, then the scene (robot, marker, nearest box, gizmo); the scene is left
        to a newer pose already waiting unless drawn ``SCENE_MIN_INTERVAL_S`` ago or more. The
        spacecraft's pose is integrated on every job (it depends on the path)."""
        with self.lock:
            q = self.q.copy()
            q_prev = self.q_drawn.copy()
            floating = self.floating
            base = self.base.copy()
            entry = self.entry
        t0 = time.perf_counter()
        if floating:
            base = integrate_base(self.robot, q_prev, q, base)
        smap = entry.smap if entry.ready and not entry.placeholder else None
        r = readout(smap, self.robot, q)
        self.last_readout = r
        with self.lock:
            self.q_drawn = q
            if floating:
                self.base = base
        with self.lock:
            arrived, self._unserved = self._unserved, None
        self.readout.show_readout(r, q, base, self.gizmo.stats.amplification, placeholder=entry.placeholder,
                                  indexing=smap is None and not entry.placeholder, arrived=arrived)
        if arrived is not None:
            self.timings["latency"].append(time.perf_counter() - arrived)
        self.gizmo.md.content = self.gizmo.markdown(self.readout.interval_text(), r.measure)
        if self.first_readout_at is None:
            self.first_readout_at = time.perf_counter()
            self.explorer.delayed.schedule(self._reveal_key, SCENE_REVEAL_S, self.reveal_scene)
        now = time.perf_counter()
        if not self.worker.pending("pose") or now - self._scene_drawn >= SCENE_MIN_INTERVAL_S:
            self._scene_drawn = now
            self.robot_view.set_configuration(q)
            self.robot_view.set_base(base)
            self._draw_marker()
            if smap is not None and r.nearest >= 0:
                self.map_view.set_nearest(smap.lower[r.nearest], smap.upper[r.nearest])
            else:
                self.map_view.set_nearest(None, None)
            self.gizmo.place(q, base)
        self.timings["pose"].append(time.perf_counter() - t0)

    @property
    def _reveal_key(self) -> str:
        return f"reveal-{self.client.client_id}"

    def reveal_scene(self) -> None:
        """Show the scene's top nodes (hidden at the session's start)."""
        if self.closed:
            return
        for node in self.scene_roots:
            node.visible = True
        self.request_update(pose=False)  # the slice job draws the frame first if none is drawn yet

    def _draw_marker(self) -> None:
        if self.map_view.frame is None:
            return
        with self.lock:
            q = self.q.copy()
            inside = self.slice.contains(q, self.entry.smap.searched)
        self.map_view.set_marker(q, inside)

    def _worker_error(self, exc: BaseException) -> None:
        self.worker_errors.append(f"{type(exc).__name__}: {exc}")
        self.notify("Error", str(exc).splitlines()[0] if str(exc) else type(exc).__name__, color="red", seconds=8.0)

    def notify(self, title: str, body: str, *, color: str | None = None, seconds: float = 6.0) -> None:
        if self.closed:
            return
        try:
            self.client.add_notification(title, body, color=color, auto_close_seconds=seconds)
        except Exception:
            pass

    def close(self) -> None:
        """The client went away: stop the worker and any computation."""
        self.closed = True
        self.explorer.delayed.cancel(self._reveal_key)
        self.worker.stop()
        self.readout.close()
        self.planner.stop()
        self.compute.cancel()
        refine = getattr(getattr(self, "map_file", None), "refine", None)
        if refine is not None:
            refine.cancel()  # "Refine here" too, at once (not at its next message)
