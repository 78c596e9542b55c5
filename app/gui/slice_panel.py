"""The Map slice folder: the slice's three axes, its half-thickness, the other joints' values
(following the joints or set by hand), the cube budget, the legend and the slice's summary.

Callbacks update the session's ``SliceState`` under its lock and ask for the frame or the
slice to be redrawn (``Session.request_update``); values the server assigns
(``event.client is None``) are ignored.
"""

from __future__ import annotations

from typing import Any

from app.logic.slice_state import set_axis
from app.scene.map_view import legend_html


class SlicePanel:
    """The Map slice folder of one session."""

    def __init__(self, session: Any):
        self.session = session
        gui = session.client.gui
        names = session.robot.joint_names
        self.axis_dropdowns = []
        for slot, label in enumerate(("x axis", "y axis", "z axis")):
            d = gui.add_dropdown(label, options=list(names), initial_value=names[session.slice.axes[slot]])
            d.on_update(self._axis_callback(slot))
            self.axis_dropdowns.append(d)
        self.thickness = gui.add_slider("half-thickness [rad]", min=0.001, max=0.3, step=0.001,
                                        initial_value=session.slice.half_thickness)
        self.thickness.on_update(self._on_thickness)
        self.follow_box = gui.add_checkbox("slice follows joints", initial_value=True)
        self.follow_box.on_update(self._on_follow)
        self.sliders: list[Any] = []
        for i, name in enumerate(names):
            s = gui.add_slider(f"slice {name}", min=0.0, max=1.0, step=0.001, initial_value=0.5)
            s.on_update(self._slice_callback(i))
            self.sliders.append(s)
        self.max_cubes = gui.add_number("max cubes (then points)", initial_value=session.map_view.max_cubes,
                                        min=0, max=1_000_000, step=100)
        self.max_cubes.on_update(self._on_max_cubes)
        gui.add_html(legend_html())
        self.md = gui.add_markdown("")

    def _slice_callback(self, i: int):
        def cb(event: Any) -> None:
            if event.client is None:
                return
            s = self.session
            with s.lock:
                s.slice.values[i] = float(event.target.value)
            s.request_update(pose=True)
        return cb

    def _axis_callback(self, slot: int):
        def cb(event: Any) -> None:
            if event.client is None:
                return
            s = self.session
            coord = s.robot.joint_names.index(event.target.value)
            with s.lock:
                s.slice.axes = set_axis(s.slice.axes, slot, coord)
                for k, d in enumerate(self.axis_dropdowns):
                    s._set_silently(d, s.robot.joint_names[s.slice.axes[k]])
            s.worker.submit("frame", s._update_frame)
            s.request_update()
        return cb

    def _on_thickness(self, event: Any) -> None:
        if event.client is None:
            return
        s = self.session
        with s.lock:
            s.slice.half_thickness = float(event.target.value)
        s.request_update()

    def _on_follow(self, event: Any) -> None:
        if event.client is None:
            return
        s = self.session
        with s.lock:
            s.slice.follow_joints = bool(event.target.value)
            if s.slice.follow_joints:
                s._sync_slice_to_q()
        s.request_update()

    def _on_max_cubes(self, event: Any) -> None:
        if event.client is None:
            return
        s = self.session
        s.map_view.max_cubes = int(event.target.value)
        s._slice_key = None
        s.request_update()
