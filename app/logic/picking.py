"""Which drawn box the user points at, and what the explorer says about it (no viser here).

* ``ray_pick``: the drawn box a ray meets first (point mode: the client draws points, the
  server intersects the click's ray with the boxes behind them, slab test).
* ``project``: view positions to the client's screen (viser's camera: OpenCV axes, +z
  forward, +y down; screen coordinates 0..1 from the upper-left corner), for a rectangle
  selection.
* ``describe_box``: one map box by joint name, its status, the run or refinement that
  produced it and what its certificate says.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from smap_core.maps.merge import refinements
from smap_core.maps.palette import STATUS_NAMES


def ray_pick(origin: np.ndarray, direction: np.ndarray, centres: np.ndarray, sizes: np.ndarray) -> int | None:
    """Index of the box (centres, sizes (K, 3), same frame as the ray) the ray meets first, or None."""
    if len(centres) == 0:
        return None
    o = np.asarray(origin, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64)
    d = np.where(np.abs(d) < 1e-12, 1e-12, d)  # an axis-parallel ray: no division by zero
    lo = centres - 0.5 * sizes
    hi = centres + 0.5 * sizes
    t1, t2 = (lo - o) / d, (hi - o) / d
    near = np.minimum(t1, t2).max(axis=1)
    far = np.maximum(t1, t2).min(axis=1)
    hit = (far >= np.maximum(near, 0.0))
    if not hit.any():
        return None
    near = np.where(hit, np.maximum(near, 0.0), np.inf)
    return int(np.argmin(near))


def project(points: np.ndarray, position: np.ndarray, wxyz: np.ndarray, fov: float, aspect: float) -> np.ndarray:
    """(K, 2) screen coordinates (0..1, OpenCV image axes) of world ``points`` (K, 3); nan behind the camera."""
    w, x, y, z = (float(v) for v in wxyz)
    R = Rotation.from_quat([x, y, z, w]).as_matrix()  # R_world_camera
    p = (np.asarray(points, dtype=np.float64) - np.asarray(position, dtype=np.float64)) @ R  # camera frame
    t = np.tan(0.5 * float(fov))
    with np.errstate(divide="ignore", invalid="ignore"):
        u = 0.5 + p[:, 0] / p[:, 2] / (2.0 * t * aspect)
        v = 0.5 + p[:, 1] / p[:, 2] / (2.0 * t)
    out = np.stack([u, v], axis=1)
    out[p[:, 2] <= 0] = np.nan
    return out


def in_rect(screen: np.ndarray, lo: tuple[float, float], hi: tuple[float, float]) -> np.ndarray:
    """(K,) bool: screen points inside the rectangle [lo, hi] (either corner order)."""
    a, b = np.minimum(lo, hi), np.maximum(lo, hi)
    with np.errstate(invalid="ignore"):
        return np.all((screen >= a) & (screen <= b), axis=1)


def region_of(lower: np.ndarray, upper: np.ndarray, searched: np.ndarray) -> tuple[np.ndarray, float]:
    """The refine request's (around (n,), half-width W) that covers boxes (B, n) on the searched joints."""
    lo, hi = lower.min(axis=0), upper.max(axis=0)
    around = 0.5 * (lo + hi)
    w = float(np.max(np.where(searched, 0.5 * (hi - lo), 0.0)))
    return around, w


def produced_by(smap: Any, lower: np.ndarray, upper: np.ndarray) -> str:
    """The run or the refinement that made a box: the latest refinement whose sub-box holds it, else the map's run."""
    searched = np.asarray(smap.searched)
    for k, r in reversed(list(enumerate(refinements(smap)))):
        rlo, rhi = np.asarray(r.get("lower"), float), np.asarray(r.get("upper"), float)
        if rlo.shape == lower.shape and np.all(np.where(searched, (lower >= rlo) & (upper <= rhi), True)):
            return (f"refinement {k + 1} (epsilon {float(r.get('epsilon', float('nan'))):g} rad, "
                    f"{r.get('created', '?')}, around {np.round(np.asarray(r.get('around', [])), 3).tolist()})")
    return (f"the map's run (criterion `{smap.criterion}`, epsilon {smap.epsilon:g} rad, created "
            f"{smap.created or '?'})")


SCOPE = {
    2: "proven singular: det J* takes both signs at two points of the box, both signs proven by interval "
       "arithmetic, so a singular configuration lies in it",
    1: "heuristic: kept because a float sampling saw a sign change; no claim is proven about it",
    0: "undecided: the search reached epsilon without proving it free; it may or may not hold a singular configuration",
}
"""What each status's certificate says about the box."""


def describe_box(smap: Any, row: int, joint_names: list[str]) -> str:
    """Markdown: the map box ``row`` by joint name, its status, what produced it and its certificate's scope."""
    lo, hi = smap.lower[row], smap.upper[row]
    status = int(smap.status[row])
    lines = [f"**box #{row}**: {STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else status}",
             "", "| joint | lower | upper |", "| --- | --- | --- |"]
    for i, name in enumerate(joint_names):
        if smap.searched[i]:
            lines.append(f"| {name} | `{lo[i]:+.4f}` | `{hi[i]:+.4f}` |")
        else:
            lines.append(f"| {name} | all values | (not searched) |")
    unsearched = [n for i, n in enumerate(joint_names) if not smap.searched[i]]
    scope = SCOPE.get(status, "")
    if unsearched:
        scope += f"; it holds for every value of {', '.join(unsearched)}"
    lines += ["", f"produced by {produced_by(smap, lo, hi)}.", "", f"certificate: {scope}."]
    return "\n".join(lines)
