"""Inspect a box: click a box of the slice to see its bounds by joint name, its status, the
run or refinement that made it and its certificate's scope (``app.logic.picking``), and
refine it; a rectangle drawn with Shift held sets the refine region.

* Cubes: viser's batched mesh ``on_click`` gives the instance index, i.e. the drawn box.
* Points (very large slices): the scene's ``on_click`` gives the click's ray; the server
  intersects it with the drawn boxes (``ray_pick``).
* Shift + drag: ``scene.on_rect_select`` gives the rectangle on the screen; the drawn boxes
  whose centres project into it (the client's camera) set the refine panel's sub-box (centre
  and W covering them on the searched joints).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.logic.picking import describe_box, in_rect, project, ray_pick, region_of
from app.scene.map_view import VIEW_ORIGIN

PICK_RGB = (250, 200, 0)


class BoxPanel:
    """The box picked in the slice, its description and "Refine this box"."""

    def __init__(self, session: Any):
        self.s = session
        gui = session.client.gui
        self.md = gui.add_markdown("click a box of the slice to inspect it; Shift + drag a rectangle to set the "
                                   "refine region")
        self.refine_button = gui.add_button("Refine this box", disabled=True,
                                            hint="recompute this box (or the selection) finer and merge it (Map tab's settings)")
        self.refine_button.on_click(lambda _: self.refine())
        self.picked: int | None = None
        """The map row of the box picked last."""
        self.selection: tuple[np.ndarray, float, int] | None = None
        """(around, W, boxes) of the last rectangle selection."""
        self.highlight = session.client.scene.add_box("/map/picked", color=PICK_RGB, dimensions=(0.01, 0.01, 0.01),
                                                      wireframe=True, visible=False)
        session.map_view.on_cube_click = self._on_cube_click
        session.client.scene.on_click()(self._on_scene_click)
        session.client.scene.on_rect_select(modifier="shift")(self._on_rect)

    # ------------------------------------------------------------------ events (viser's thread pool)
    def _on_cube_click(self, event: Any) -> None:
        geo = self.s.map_view.geometry
        k = event.instance_index
        if geo is None or k is None or not 0 <= int(k) < len(geo) or self.s.map_view.drawing != "cubes":
            return
        self.pick(int(geo.rows[int(k)]))

    def _on_scene_click(self, event: Any) -> None:
        mv = self.s.map_view
        geo = mv.geometry
        if geo is None or mv.drawing != "points" or event.ray_origin is None:
            return  # cubes answer their own clicks
        k = ray_pick(np.asarray(event.ray_origin) - VIEW_ORIGIN, np.asarray(event.ray_direction), geo.centres, geo.sizes)
        if k is not None:
            self.pick(int(geo.rows[k]))

    def _on_rect(self, event: Any) -> None:
        mv, cam = self.s.map_view, event.client.camera
        geo = mv.geometry
        if geo is None or len(geo) == 0:
            return
        screen = project(geo.centres + VIEW_ORIGIN, cam.position, cam.wxyz, cam.fov, cam.aspect)
        inside = np.flatnonzero(in_rect(screen, event.screen_min, event.screen_max))
        self.select_rows(geo.rows[inside])

    # ------------------------------------------------------------------ actions
    def pick(self, row: int) -> None:
        """Show map box ``row`` and highlight it."""
        smap = self.s.entry.smap
        if not 0 <= row < len(smap):
            return
        self.selection = None
        self.md.content = describe_box(smap, row, list(self.s.robot.joint_names))
        self.refine_button.disabled = False
        self.refine_button.label = "Refine this box"
        frame = self.s.map_view.frame
        if frame is not None:
            vlo, vhi = frame.point(smap.lower[row]), frame.point(smap.upper[row])
            self.highlight.position = tuple(float(v) for v in 0.5 * (vlo + vhi))
            self.highlight.dimensions = tuple(float(v) for v in np.maximum(vhi - vlo, 1e-3) * 1.06)
            self.highlight.visible = True
        self.picked = row  # last: whoever sees it set sees the panel and the highlight updated

    def select_rows(self, rows: np.ndarray) -> None:
        """A rectangle selected the map boxes ``rows``: they set the refine region."""
        smap = self.s.entry.smap
        rows = np.asarray(rows, dtype=np.int64)
        if rows.size == 0:
            self.md.content = "the rectangle holds no box of the slice"
            return
        around, w = region_of(smap.lower[rows], smap.upper[rows], np.asarray(smap.searched))
        self.picked = None
        refine = self.s.map_file.refine
        refine.set_region(around, w)
        names = [n for i, n in enumerate(self.s.robot.joint_names) if smap.searched[i]]
        centre = ", ".join(f"{n} {around[i]:+.3f}" for i, n in enumerate(self.s.robot.joint_names) if smap.searched[i])
        self.md.content = (f"**selection**: {rows.size:,} boxes; refine region centred at {centre}, half-width W = "
                           f"{w:.4f} rad over {', '.join(names)} (the Map tab's \"Refine here\" uses it too).")
        self.refine_button.disabled = False
        self.refine_button.label = "Refine the selection"
        self.highlight.visible = False
        self.selection = (around, w, int(rows.size))  # last, as in pick

    def refine(self) -> None:
        smap = self.s.entry.smap
        refine = self.s.map_file.refine
        if self.selection is not None:
            refine.start(around=self.selection[0])
        elif self.picked is not None and self.picked < len(smap):
            around, w = region_of(smap.lower[[self.picked]], smap.upper[[self.picked]], np.asarray(smap.searched))
            refine.set_region(around, w)
            refine.start(around=around)
