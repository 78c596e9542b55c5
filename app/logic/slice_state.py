"""A client's slice of the map: its three axes, the other coordinates' values, the thickness (no viser here).

``SliceState`` holds them; ``default_axes`` picks the first view's axes (searched joints
first) and ``set_axis`` changes one axis, swapping when the joint is already on another.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from app.logic.slicing import slice_coords

DEFAULT_HALF_THICKNESS = 0.03
"""Slice half-thickness, rad (the paper's Fig. 3)."""


@dataclass
class SliceState:
    """The view's axes (three map coordinates), the other coordinates' values and the thickness."""

    axes: tuple[int, int, int]
    values: np.ndarray
    """(n,) slice values; only the searched non-axis coordinates are used."""
    half_thickness: float = DEFAULT_HALF_THICKNESS
    follow_joints: bool = True
    """When True, moving a joint moves the slice value of that coordinate too."""

    def fixed(self, searched: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(coords (k,), values (k,)) that the slice fixes."""
        coords = slice_coords(searched, self.axes)
        return coords, self.values[coords]

    def contains(self, q: np.ndarray, searched: np.ndarray) -> bool:
        """Whether ``q`` lies in the slab (its marker is then drawn in full colour)."""
        coords, vals = self.fixed(searched)
        return bool(np.all(np.abs(np.asarray(q)[coords] - vals) <= self.half_thickness + 1e-12))


def default_axes(smap: Any, n: int) -> tuple[int, int, int]:
    """Three distinct coordinates for the view: searched ones first, in map order."""
    searched = list(np.flatnonzero(np.asarray(smap.searched))) if smap is not None else list(range(n))
    rest = [i for i in range(n) if i not in searched]
    pick = (searched + rest)[:3]
    while len(pick) < 3:  # fewer than three coordinates: repeat the last one
        pick.append(pick[-1])
    return (int(pick[0]), int(pick[1]), int(pick[2]))


def set_axis(axes: tuple[int, int, int], slot: int, coord: int) -> tuple[int, int, int]:
    """``axes`` with ``axes[slot] = coord``; the slot that held ``coord`` gets the old value (swap)."""
    out = list(axes)
    if coord in out:
        other = out.index(coord)
        out[other] = out[slot]
    out[slot] = coord
    return (out[0], out[1], out[2])
