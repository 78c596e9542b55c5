"""The paper's figures from maps and planner runs (matplotlib, Agg backend).

* ``projection_figure``: Fig. 2, the map projected on two joints (every box's rectangle).
* ``slices_figure``: Fig. 3, slices of a map: the boxes meeting
  ``|q_i - v_i| <= half_thickness`` for the chosen values ``v_i`` of the other joints,
  projected on two joints.
* ``plan_figure``: Fig. 4, planner iterates on a slice, beside the manipulability
  baseline, with det J* (a map of ``det J* = 0``) or sigma_min J* (a map of
  ``rank J* < 6``, a redundant arm: ``smap_core.maps.measure``) and the distance along the
  iterations.

Joint arguments are 0-based indices in the API and 1-based numbers in the CLI.  Any two
coordinates of a map can be the axes (e.g. any two of the six searched joints of a 7-joint
map); titles name the singular set the map encloses (``SMap.singularity``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from smap_core.errors import SmapError
from smap_core.maps.measure import CROSSING, MEASURE, run_measure
from smap_core.maps.palette import BASELINE_RGB, PLAN_RGB, STATUS_RGB, hex_color
from smap_core.maps.smap import SINGULARITY, SMap

_STATUS_COLOURS = {k: hex_color(rgb) for k, rgb in enumerate(STATUS_RGB)}
_PLAN, _BASELINE = hex_color(PLAN_RGB), hex_color(BASELINE_RGB)
_STATUS_LABELS = {0: "undecided at epsilon", 1: "heuristic", 2: "proven singular"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _check_axes(smap: SMap, x: int, y: int) -> None:
    for name, j in (("x", x), ("y", y)):
        if not 0 <= j < smap.n:
            raise SmapError(f"{name} joint must be 1..{smap.n}, got {j + 1}")
    if x == y:
        raise SmapError("x and y must be different joints")


def _draw_boxes(ax: Any, smap: SMap, keep: np.ndarray, x: int, y: int) -> int:
    from matplotlib.collections import PolyCollection

    drawn = 0
    for status in (0, 1, 2):
        sel = keep & (smap.status == status)
        if not sel.any():
            continue
        rect = np.unique(np.stack([smap.lower[sel, x], smap.lower[sel, y], smap.upper[sel, x], smap.upper[sel, y]],
                                  axis=1), axis=0)
        verts = np.stack([rect[:, [0, 1]], rect[:, [2, 1]], rect[:, [2, 3]], rect[:, [0, 3]]], axis=1)
        ax.add_collection(PolyCollection(verts, facecolors=_STATUS_COLOURS[status], edgecolors="none", alpha=0.8,
                                         label=f"{_STATUS_LABELS[status]} ({int(sel.sum())})"))
        drawn += int(sel.sum())
    ax.set_xlim(smap.search_lower[x], smap.search_upper[x] if smap.search_upper[x] > smap.search_lower[x]
                else smap.search_lower[x] + 1e-3)
    ax.set_ylim(smap.search_lower[y], smap.search_upper[y] if smap.search_upper[y] > smap.search_lower[y]
                else smap.search_lower[y] + 1e-3)
    ax.set_xlabel(f"{smap.joints[x]} [rad]")
    ax.set_ylabel(f"{smap.joints[y]} [rad]")
    return drawn


def projection_figure(smap: SMap, x: int = 0, y: int = 1, *, title: str | None = None) -> Any:
    """Fig. 2: every box projected on joints ``x`` and ``y`` (0-based)."""
    _check_axes(smap, x, y)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 5), constrained_layout=True)
    _draw_boxes(ax, smap, np.ones(len(smap), dtype=bool), x, y)
    ax.set_title(title or f"S-Map of {smap.robot}, {SINGULARITY[smap.singularity]} ({len(smap)} boxes, "
                          f"{smap.criterion}, eps {smap.epsilon:g} rad)")
    if len(smap):
        ax.legend(loc="upper right", fontsize=8)
    return fig


def slices_figure(smap: SMap | Sequence[SMap], x: int, y: int, at: Sequence[dict[int, float]], *,
                  half_thickness: float = 0.03) -> Any:
    """Fig. 3: one panel per slice; slice ``at[k]`` maps joint index -> value.

    ``smap`` may be one map or one per slice (e.g. from ``SMap.read_region`` of each slab,
    so that a large file is never read whole).
    """
    maps = list(smap) if isinstance(smap, (list, tuple)) else [smap] * len(at)
    if len(maps) != len(at):
        raise SmapError(f"give one map per slice ({len(at)}), got {len(maps)}")
    smap = maps[0]
    _check_axes(smap, x, y)
    if half_thickness < 0:
        raise SmapError(f"half thickness must be >= 0, got {half_thickness}")
    if not at:
        raise SmapError("give at least one slice")
    plt = _plt()
    cols = min(3, len(at))
    rows = (len(at) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 4.0 * rows), constrained_layout=True, squeeze=False)
    for k, values in enumerate(at):
        smap = maps[k]
        ax = axes[k // cols][k % cols]
        for j in values:
            if not 0 <= j < smap.n or j in (x, y):
                raise SmapError(f"slice joint {j + 1} must be one of the other joints 1..{smap.n}")
        vals = {j: v for j, v in values.items() if smap.searched[j]}
        drawn = _draw_boxes(ax, smap, smap.slice_mask(vals, half_thickness), x, y)
        label = ", ".join(f"{smap.joints[j]}={v:.3f}" for j, v in values.items())
        ax.set_title(f"{label}\n+-{half_thickness:g} rad: {drawn} boxes", fontsize=9)
    for k in range(len(at), rows * cols):
        axes[k // cols][k % cols].axis("off")
    fig.suptitle(f"Slices of the S-Map of {maps[0].robot} ({SINGULARITY[maps[0].singularity]})")
    return fig


def plan_figure(smap: SMap, result: Any, baseline: Any | None = None, *, x: int = 0, y: int = 1,
                half_thickness: float = 0.03, crossings: np.ndarray | None = None) -> Any:
    """Fig. 4: iterates on the slice through q0 (other joints at q0's values), the measure, distance.

    The measure is det J* for a map of ``det J* = 0`` and sigma_min J* for one of
    ``rank J* < 6`` (``PlanResult.dets`` / ``sigma_mins``); ``crossings`` marks the baseline's
    steps across det J* = 0, or through the map (``smap_core.maps.measure.crossings``).
    """
    _check_axes(smap, x, y)
    notion = smap.singularity
    plt = _plt()
    q0 = result.iterates[0]
    fig, (a0, a1, a2) = plt.subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
    vals = {j: float(q0[j]) for j in range(smap.n) if j not in (x, y) and smap.searched[j]}
    _draw_boxes(a0, smap, smap.slice_mask(vals, half_thickness), x, y)
    a0.plot(result.iterates[:, x], result.iterates[:, y], "o-", color=_PLAN, ms=4, label="S-Map planner")
    if baseline is not None:
        a0.plot(baseline.iterates[:, x], baseline.iterates[:, y], "s--", color=_BASELINE, ms=4,
                label="manipulability constraint")
        if crossings is not None and crossings.any():
            k = np.flatnonzero(crossings)
            a0.plot(baseline.iterates[k + 1, x], baseline.iterates[k + 1, y], "x", color="k", ms=9,
                    label=CROSSING[notion])
    a0.plot([q0[x]], [q0[y]], "k*", ms=10, label="q0")
    a0.legend(fontsize=8)
    a0.set_title(f"slice through q0, +-{half_thickness:g} rad", fontsize=9)
    a1.plot(run_measure(result, notion), "o-", color=_PLAN, label="S-Map planner")
    if baseline is not None:
        a1.plot(run_measure(baseline, notion), "s--", color=_BASELINE, label="manipulability constraint")
    a1.axhline(0.0, color="k", lw=0.8)
    a1.set_xlabel("iteration")
    a1.set_ylabel(MEASURE[notion])
    a1.legend(fontsize=8)
    a2.plot(result.distances, "o-", color=_PLAN, label=f"S-Map planner ({result.method} distance)")
    if baseline is not None and np.any(np.isfinite(baseline.distances)):
        a2.plot(baseline.distances, "s--", color=_BASELINE, label="manipulability constraint")
    delta = result.extra.get("delta")
    if delta is not None:
        a2.axhline(delta, color="grey", ls=":", label="Delta")
    a2.axhline(0.0, color="k", lw=0.8)
    a2.set_xlabel("iteration")
    a2.set_ylabel("distance to the S-Map [rad]")
    a2.legend(fontsize=8)
    return fig


def save_figure(fig: Any, paths: Sequence[str | os.PathLike]) -> list[str]:
    """Write ``fig`` to each path (format from the suffix: .png or .svg); returns the paths."""
    out = []
    for p in paths:
        p = os.fspath(p)
        if not p.endswith((".png", ".svg")):
            raise SmapError(f"figure files must end in .png or .svg, got {p!r}")
        folder = os.path.dirname(p) or "."
        if not os.path.isdir(folder):
            raise SmapError(f"output folder {folder!r} does not exist")
        fig.savefig(p, dpi=150)
        out.append(p)
    _plt().close(fig)
    return out
