"""The 3-D map view of one client: a slice of the map as boxes, axes, marker and plans.

Scene tree (per client), all under ``/map`` placed beside the robot::

    /map/outline        the search region's outline (the view cube)
    /map/axes, /map/ticks, /map/labels/...   axis lines, tick marks, joint names and values
    /map/slice          the boxes meeting the slice: ONE batched mesh of unit cubes
    /map/points         the lighter drawing (box centres as points) for large slices
    /map/marker         the current configuration
    /map/nearest        the nearest box (wireframe)
    /map/plan/steps     planner iterates (polyline + points); /map/plan/baseline likewise
    /map/stream         a running refinement's boxes found so far (``set_stream``), in their
                        own colours; /map/stream/outline its sub-box, which /map/slice leaves out

Each axis's search range is scaled onto ``VIEW_SIZE`` metres (a plot, not joint space to
scale).  Box colours are opaque (transparency would re-sort every instance each frame).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.logic.slicing import (UNIT_CUBE_FACES, UNIT_CUBE_VERTICES, SliceGeometry, SliceIndex, ViewFrame, box_edges,
                               nice_ticks, slice_geometry)
from smap_core.maps.merge import box_minus_box
from smap_core.maps.palette import STATUS_NAMES, STATUS_RGB, css_color

VIEW_ORIGIN = np.array([1.4, -0.6, 0.0])
"""Where the view cube's corner sits in the world, metres (beside the robot)."""

MAX_CUBES = 30_000
"""Above this many boxes a slice is drawn as points (the setting "max cubes" changes it per
client; measured on the headless test browser: docs/explorer.md, "Drawing budget")."""

MAX_POINTS = 400_000
"""Above this many boxes the points are thinned (every k-th drawn), and the view says so."""

STREAM_COLORS = np.array([
    [0, 185, 200],    # 0 undecided (a unit's leaves are not proven yet): teal
    [0, 140, 185],    # 1 heuristic
    [0, 90, 160],     # 2 proven singular: deep blue
], dtype=np.uint8)
"""RGB per status of the boxes a running refinement has found (``/map/stream``)."""

STREAM_OUTLINE_COLOR = (20, 130, 160)

MARKER_COLOR = (20, 90, 230)
"""The current configuration's marker, when it lies in the slab (``MARKER_OFF_COLOR`` otherwise)."""
MARKER_OFF_COLOR = (150, 160, 185)
NEAREST_COLOR = (40, 200, 90)
"""The nearest box's wireframe."""


@dataclass
class Stream:
    """A running refinement's boxes and its sub-box (the cut that the map's slice leaves out)."""

    lower: np.ndarray
    """(B, n) boxes found so far."""
    upper: np.ndarray
    status: np.ndarray
    """(B,) uint8."""
    cut_lower: np.ndarray
    """(n,) the sub-box being recomputed."""
    cut_upper: np.ndarray
    cut_axes: np.ndarray
    """(n,) bool: the coordinates the cut applies on (the map's searched ones)."""


class MapView:
    """Draws slices of a map into a client's scene. Not thread-safe: call from one worker."""

    def __init__(self, target: Any):
        self.target = target
        self.scene = target.scene
        self.root = self.scene.add_frame("/map", show_axes=False, position=VIEW_ORIGIN)
        self.frame: ViewFrame | None = None
        self._decor: list[Any] = []
        self._mesh = None
        self._points = None
        self._mesh_capacity = 0
        self.marker = self.scene.add_icosphere("/map/marker", radius=0.025, color=MARKER_COLOR, subdivisions=2)
        self.nearest = self.scene.add_box("/map/nearest", color=NEAREST_COLOR, dimensions=(0.01, 0.01, 0.01),
                                          wireframe=True, visible=False)
        self._plan_nodes: dict[str, list[Any]] = {}
        self.geometry: SliceGeometry | None = None
        self.last_seconds = 0.0
        self.max_cubes = MAX_CUBES
        self.on_cube_click: Any = None
        """Called with viser's click event (``instance_index``: the drawn box) on a cube of the slice."""
        self.stream: Stream | None = None
        self.stream_geometry: SliceGeometry | None = None
        """The drawn part of ``stream`` (the boxes meeting the slice)."""
        self._stream_outline: Any = None
        self._stream_mesh: Any = None
        self._stream_points: Any = None
        self._stream_outline_key: tuple | None = None
        self._slab: tuple[np.ndarray, np.ndarray, float] | None = None
        """The last slice drawn: coordinates, values, half-thickness."""

    # ------------------------------------------------------------------ axes
    def set_frame(self, frame: ViewFrame, names: tuple[str, str, str]) -> None:
        """Draw the outline, axes, ticks and labels of a view frame."""
        for node in self._decor:
            try:
                node.remove()
            except Exception:
                pass
        self._decor = []
        self.frame = frame
        s = frame.size
        add = self._decor.append
        add(self.scene.add_line_segments("/map/outline", box_edges(np.full(3, s / 2), np.full(3, s)),
                                         colors=(90, 90, 100), thickness=1.5, thickness_units="screen"))
        origin = np.zeros(3)
        axes_pts = np.stack([np.stack([origin, np.eye(3)[k] * s * 1.08]) for k in range(3)])
        add(self.scene.add_line_segments("/map/axes", axes_pts, colors=np.array(
            [[[220, 40, 40]] * 2, [[40, 170, 40]] * 2, [[40, 70, 220]] * 2], dtype=np.uint8), thickness=3.0, thickness_units="screen"))
        ticks, labels = [], []
        for k in range(3):
            other = 1 if k == 0 else 0  # x ticks hang towards -y, y and z ticks towards -x
            for v in nice_ticks(frame.lo[k], frame.hi[k], count=4):
                p = np.zeros(3)
                p[k] = (v - frame.lo[k]) * frame.scale[k]
                q = p.copy()
                q[other] -= 0.03
                ticks.append(np.stack([p, q]))
                labels.append((f"/map/labels/tick{k}_{len(labels)}", f"{v:.3g}", q - np.eye(3)[other] * 0.02))
            end = np.eye(3)[k] * s * 1.12
            labels.append((f"/map/labels/axis{k}", f"{names[k]} [rad]", end))
        if ticks:
            add(self.scene.add_line_segments("/map/ticks", np.stack(ticks), colors=(60, 60, 60), thickness=2.0, thickness_units="screen"))
        for name, text, pos in labels:
            add(self.scene.add_label(name, text, position=pos, font_screen_scale=0.8 if "tick" in name else 1.0))

    # ------------------------------------------------------------------ boxes
    def show_slice(self, index: SliceIndex, status: np.ndarray, coords: np.ndarray, values: np.ndarray,
                   half_thickness: float) -> SliceGeometry:
        """Select, project and draw the boxes of a slice; returns the drawn geometry."""
        assert self.frame is not None
        t0 = time.perf_counter()
        rows = index.query(coords, values, half_thickness)
        if self.stream is None:
            geo = slice_geometry(index.lower, index.upper, status, rows, self.frame, merge=len(coords) > 0)
        else:  # a refinement is running: the map's boxes outside its sub-box only (as the merge will clip them)
            geo = self._outside_cut(index, status, rows, coords, values, half_thickness)
        self.draw(geo)
        self.geometry = geo
        self._slab = (np.asarray(coords), np.asarray(values, dtype=np.float64), float(half_thickness))
        if self.stream is not None:
            self._draw_stream()
        self.last_seconds = time.perf_counter() - t0
        return geo

    def _outside_cut(self, index: SliceIndex, status: np.ndarray, rows: np.ndarray, coords: np.ndarray,
                     values: np.ndarray, h: float) -> SliceGeometry:
        st = self.stream
        plo, phi, src, _ = box_minus_box(index.lower[rows], index.upper[rows], st.cut_lower, st.cut_upper, axes=st.cut_axes)
        meet = _meets(plo, phi, coords, values, h)
        geo = slice_geometry(plo, phi, status[rows][src], np.flatnonzero(meet), self.frame, merge=True)
        return SliceGeometry(geo.centres, geo.sizes, geo.colors, geo.status, rows[src][geo.rows], geo.total)

    # ------------------------------------------------------------------ a running refinement
    def set_stream(self, stream: Stream | None) -> SliceGeometry | None:
        """Show a running refinement's boxes (redrawn with each slice), or remove them (None).

        The map's own slice leaves the sub-box out from its next drawing on: the caller
        redraws it when the cut appears or goes.
        """
        self.stream = stream
        if stream is None:
            self.stream_geometry = None
            self._remove_stream_nodes()
            return None
        self._draw_stream()
        return self.stream_geometry

    def _remove_stream_nodes(self) -> None:
        for node in (self._stream_outline, self._stream_mesh, self._stream_points):
            if node is not None:
                try:
                    node.remove()
                except Exception:
                    pass
        self._stream_outline = self._stream_mesh = self._stream_points = None
        self._stream_outline_key = None

    def _draw_stream(self) -> None:
        """The stream's boxes meeting the last slice; the mesh is updated in place (no flicker per batch)."""
        st = self.stream
        if st is None or self.frame is None:
            return
        coords, values, h = self._slab if self._slab is not None else (np.zeros(0, np.int64), np.zeros(0), 0.0)
        rows = np.flatnonzero(_meets(st.lower, st.upper, coords, values, h))
        geo = slice_geometry(st.lower, st.upper, st.status, rows, self.frame, merge=True)
        geo = SliceGeometry(geo.centres, geo.sizes, STREAM_COLORS[np.minimum(geo.status, 2)], geo.status, geo.rows, geo.total)
        key = (self.frame.axes, self.frame.lo.tobytes(), self.frame.hi.tobytes(), st.cut_lower.tobytes(), st.cut_upper.tobytes())
        if key != self._stream_outline_key:
            vlo, vhi = self.frame.point(st.cut_lower), self.frame.point(st.cut_upper)
            self._stream_outline = self.scene.add_line_segments(
                "/map/stream/outline", box_edges(0.5 * (vlo + vhi), np.maximum(vhi - vlo, 1e-3)),
                colors=STREAM_OUTLINE_COLOR, thickness=2.0, thickness_units="screen")
            self._stream_outline_key = key
        k = len(geo)
        if k <= self.max_cubes:
            if self._stream_points is not None:
                self._stream_points.visible = False
            self._stream_mesh = self._cubes("/map/stream/boxes", self._stream_mesh, geo)
        else:
            if self._stream_mesh is not None:
                self._stream_mesh.visible = False
            size = float(np.median(geo.sizes.min(axis=1)))
            self._stream_points = self.scene.add_point_cloud(
                "/map/stream/points", geo.centres, geo.colors, point_size=max(size, 0.004), point_shape="square",
                precision="float32")
        self.stream_geometry = geo

    def draw(self, geo: SliceGeometry) -> None:
        k = len(geo)
        if k <= self.max_cubes:
            if self._points is not None:
                self._points.visible = False
            self._draw_cubes(geo)
        else:
            if self._mesh is not None:
                self._mesh.visible = False
            self._draw_points(geo)

    def _draw_cubes(self, geo: SliceGeometry) -> None:
        new = self._mesh is None
        self._mesh = self._cubes("/map/slice", self._mesh, geo)
        if new:
            self._mesh.on_click(lambda event: self.on_cube_click(event) if self.on_cube_click is not None else None)

    def _cubes(self, name: str, mesh: Any, geo: SliceGeometry) -> Any:
        """Draw ``geo`` as one batched cube mesh at ``name``: a new node, or ``mesh`` updated
        in one atomic message (an empty slice: one invisible instance keeps the arrays valid)."""
        k = len(geo)
        wxyz = np.broadcast_to(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32), (max(k, 1), 4))
        if k == 0:
            pos, scl, col = np.zeros((1, 3), np.float32), np.full((1, 3), 1e-6, np.float32), np.zeros((1, 3), np.uint8)
        else:
            pos, scl, col = geo.centres, geo.sizes, geo.colors
        if mesh is None:
            return self.scene.add_batched_meshes_simple(
                name, UNIT_CUBE_VERTICES, UNIT_CUBE_FACES, batched_wxyzs=wxyz, batched_positions=pos,
                batched_scales=scl, batched_colors=col, lod="off", flat_shading=True, cast_shadow=False,
                receive_shadow=False)
        with self.target.atomic():
            mesh.batched_wxyzs = wxyz
            mesh.batched_positions = pos
            mesh.batched_scales = scl
            mesh.batched_colors = col
            mesh.visible = True
        return mesh

    def _draw_points(self, geo: SliceGeometry) -> None:
        k = len(geo)
        step = int(np.ceil(k / MAX_POINTS)) if k > MAX_POINTS else 1
        pts, col = geo.centres[::step], geo.colors[::step]
        size = float(np.median(geo.sizes[::step].min(axis=1))) if k else 0.01
        if self._points is not None:
            try:
                self._points.remove()
            except Exception:
                pass
        self._points = self.scene.add_point_cloud("/map/points", pts, col, point_size=max(size, 0.004),
                                                  point_shape="square", precision=point_precision(pts, size))

    @property
    def drawing(self) -> str:
        """"cubes" or "points": how the current slice is drawn."""
        return "points" if self.geometry is not None and len(self.geometry) > self.max_cubes else "cubes"

    # ------------------------------------------------------------------ marker, nearest box
    def set_marker(self, q: np.ndarray, in_slab: bool) -> None:
        assert self.frame is not None
        self.marker.position = self.frame.point(q)
        self.marker.color = MARKER_COLOR if in_slab else MARKER_OFF_COLOR

    def set_nearest(self, lower: np.ndarray | None, upper: np.ndarray | None) -> None:
        """Highlight the nearest box (its projection on the axes), or hide the highlight."""
        if lower is None or self.frame is None:
            self.nearest.visible = False
            return
        vlo, vhi = self.frame.point(lower), self.frame.point(upper)
        self.nearest.position = 0.5 * (vlo + vhi)
        self.nearest.dimensions = tuple(np.maximum(vhi - vlo, 1e-3) * 1.04)
        self.nearest.visible = True

    # ------------------------------------------------------------------ plans
    def set_plan(self, name: str, iterates: np.ndarray | None, color: tuple[int, int, int]) -> None:
        """Draw a planner's iterates (k+1, n) as a polyline with points under /map/plan/<name>."""
        for node in self._plan_nodes.pop(name, []):
            try:
                node.remove()
            except Exception:
                pass
        if iterates is None or self.frame is None or len(iterates) == 0:
            return
        pts = self.frame.point(np.asarray(iterates))
        nodes = [self.scene.add_point_cloud(f"/map/plan/{name}/points", pts.astype(np.float32), color,
                                            point_size=0.02, point_shape="circle")]
        if len(pts) > 1:
            segs = np.stack([pts[:-1], pts[1:]], axis=1)
            nodes.append(self.scene.add_line_segments(f"/map/plan/{name}/line", segs, colors=color, thickness=3.0, thickness_units="screen"))
        self._plan_nodes[name] = nodes


def legend_html() -> str:
    """The slice's legend: status colours, the nearest box, the configuration, the proven ball."""
    legend = " ".join(f"<span style='color:{css_color(STATUS_RGB[k])}'>&#9632;</span> {STATUS_NAMES[k]}"
                      for k in (2, 1, 0))
    return (f"<div style='font-size:0.8em;padding:0 0.5em'>{legend}; "
            f"<span style='color:{css_color(NEAREST_COLOR)}'>&#9633;</span> nearest box; "
            f"<span style='color:{css_color(MARKER_COLOR)}'>&#9679;</span> configuration; "
            f"<span style='color:{css_color((40, 170, 80))}'>&#9711;</span> proven ball (radius r_lo)</div>")


def point_precision(points: np.ndarray, size: float) -> str:
    """"float16" when its rounding of the positions stays below 1/32 of the points' size, else "float32"."""
    top = float(np.max(np.abs(points))) if len(points) else 0.0
    return "float16" if 32.0 * float(np.spacing(np.float16(max(top, 1e-3)))) <= size else "float32"


def _meets(lower: np.ndarray, upper: np.ndarray, coords: np.ndarray, values: np.ndarray, h: float) -> np.ndarray:
    """(M,) bool: the boxes meeting the slab on ``coords`` at ``values`` +- ``h`` (as ``SliceIndex.query``)."""
    coords = np.asarray(coords, dtype=np.int64).reshape(-1)
    if coords.size == 0:
        return np.ones(len(lower), dtype=bool)
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    return np.all((lower[:, coords] <= values + h) & (upper[:, coords] >= values - h), axis=1)
