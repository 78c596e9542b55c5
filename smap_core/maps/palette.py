"""The colours of smap's pictures: one definition for the figures and the explorer.

A stored box has a status (``SMap.status``): 0 undecided at epsilon, 1 declared singular
by a heuristic, 2 proven to contain a singular configuration.  ``STATUS_RGB[status]`` is
its colour in the explorer's 3-D view, the review's recording and the paper-style figures
(``smap_core.maps.figures``); ``PLAN_RGB`` and ``BASELINE_RGB`` draw the planner's iterates
and the manipulability baseline's, everywhere both appear.
"""

from __future__ import annotations

import numpy as np

STATUS_RGB = np.array([
    [235, 195, 50],   # 0 undecided at epsilon: amber
    [225, 105, 25],   # 1 declared singular by a heuristic: orange
    [175, 20, 40],    # 2 proven to contain a singular configuration: red
], dtype=np.uint8)
"""RGB per box status. Shape: (3, 3), uint8."""

STATUS_NAMES = ("undecided", "heuristic", "proven singular")
"""Short name per box status (legends)."""

PLAN_RGB = (20, 150, 220)
"""The S-Map planner's iterates: blue."""

BASELINE_RGB = (160, 60, 200)
"""The manipulability baseline's iterates: purple."""


def hex_color(rgb: tuple[int, int, int] | np.ndarray) -> str:
    """``"#rrggbb"`` of an RGB triple (0..255), as matplotlib and CSS take it."""
    r, g, b = (int(c) for c in np.asarray(rgb).reshape(3))
    return f"#{r:02x}{g:02x}{b:02x}"


def css_color(rgb: tuple[int, int, int] | np.ndarray) -> str:
    """``"rgb(r,g,b)"`` of an RGB triple (uPlot series, HTML legends)."""
    r, g, b = (int(c) for c in np.asarray(rgb).reshape(3))
    return f"rgb({r},{g},{b})"
