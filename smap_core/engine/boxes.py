"""Box geometry shared by the certificates, the probes and the search."""

from __future__ import annotations

import numpy as np


def var_axes(lo: np.ndarray, hi: np.ndarray) -> list[int]:
    """Coordinates that vary in the batch (the same in every box of one search batch)."""
    return [int(i) for i in np.flatnonzero(np.any(hi > lo, axis=0))]


def corner_points(lo: np.ndarray, hi: np.ndarray, axes: list[int]) -> np.ndarray:
    """The ``2^v`` corners of each box over the coordinates ``axes``: corner ``c`` takes
    ``hi`` on ``axes[b]`` where bit ``b`` of ``c`` is set, else ``lo``. Shape: (B, 2^v, n)."""
    C = 2 ** len(axes)
    pts = np.repeat(lo[:, None, :], C, axis=1)
    corner = np.arange(C)
    for b, i in enumerate(axes):
        use_hi = (corner >> b & 1) == 1
        pts[:, use_hi, i] = hi[:, None, i]
    return pts
