"""What the on-demand certificates draw in the map view (``MapView``'s frame)::

    /map/ball               the proven ball: every configuration within r_lo of q is non-singular
                            (translucent; an ellipsoid, since each axis has its own scale)
    /map/certified/<name>   a certified path coloured by its verdict, and /map/certified/<name>/at
                            the proven crossing (or where the proof ran out)

The ball is the section of the ball in joint space by the three axes through ``q``: its
radius on each axis is ``r_lo`` in radians, drawn at that axis's scale.
"""

from __future__ import annotations

from typing import Any

import numpy as np

BALL_RGB = (40, 170, 80)
BALL_OPACITY = 0.28


class ProofView:
    """The proven ball and the certified paths of one client's map view."""

    def __init__(self, map_view: Any):
        self.mv = map_view
        self.scene = map_view.scene
        self.ball = self.scene.add_icosphere("/map/ball", radius=1.0, color=BALL_RGB, opacity=BALL_OPACITY,
                                             subdivisions=3, visible=False, cast_shadow=False, receive_shadow=False)
        self.radius = 0.0
        """The radius drawn [rad] (0: hidden)."""
        self._paths: dict[str, list[Any]] = {}

    def set_ball(self, q: np.ndarray | None, r_lo: float) -> None:
        """Draw the proven ball of radius ``r_lo`` [rad] around ``q`` (None or 0: hide it)."""
        frame = self.mv.frame
        if q is None or frame is None or not np.isfinite(r_lo) or r_lo <= 0.0:
            self.ball.visible = False
            self.radius = 0.0
            return
        self.ball.position = tuple(float(v) for v in frame.point(np.asarray(q)))
        self.ball.scale = tuple(float(v) for v in np.maximum(r_lo * frame.scale, 1e-4))
        self.ball.visible = True
        self.radius = float(r_lo)

    def set_path(self, name: str, verdict: Any | None) -> None:
        """Draw a ``PathVerdict`` (app.logic.certified) under /map/certified/<name>, or remove it (None)."""
        for node in self._paths.pop(name, []):
            try:
                node.remove()
            except Exception:
                pass
        frame = self.mv.frame
        if verdict is None or frame is None or len(verdict.path) < 2:
            return
        pts = frame.point(verdict.path).astype(np.float32)
        segs = np.stack([pts[:-1], pts[1:]], axis=1)
        colors = np.repeat(verdict.segment_colors()[:, None, :], 2, axis=1)
        nodes = [self.scene.add_line_segments(f"/map/certified/{name}", segs, colors=colors, thickness=5.0,
                                              thickness_units="screen")]
        at = verdict.point
        if at is not None:
            nodes.append(self.scene.add_icosphere(f"/map/certified/{name}/at", radius=0.03, color=verdict.color,
                                                  position=tuple(float(v) for v in frame.point(at)), subdivisions=2))
        self._paths[name] = nodes
