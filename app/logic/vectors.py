"""Joint vectors as the panels' text boxes show them (the parse is ``smap_core.cli.common.parse_vector``)."""

from __future__ import annotations

import numpy as np


def format_vector(v: np.ndarray, digits: int = 4) -> str:
    return ", ".join(f"{x:.{digits}f}" for x in np.asarray(v, dtype=np.float64))
