"""Small parsing helpers shared by the subcommands."""

from __future__ import annotations

import numpy as np

from smap_core.errors import SmapError


def parse_vector(text: str, what: str, size: int | None = None) -> np.ndarray:
    """``"0.1,0.2 0.3"`` -> array; a wrong count or a non-number is a one-line ``SmapError``."""
    parts = [p for p in text.replace(",", " ").split() if p]
    try:
        values = np.array([float(p) for p in parts])
    except ValueError:
        raise SmapError(f"{what} must be numbers separated by commas, got {text!r}") from None
    if size is not None and values.size != size:
        raise SmapError(f"{what} needs {size} values, got {values.size}")
    if not np.all(np.isfinite(values)):
        raise SmapError(f"{what} contains NaN or infinite values")
    return values


def measure_line(robot, q: np.ndarray) -> str:
    """The singularity-measure line of ``smap info`` / ``smap query`` at one configuration.

    ``det J*`` and ``|det J*|`` for a square J*; ``sigma_min J*`` and Yoshikawa's
    manipulability for a redundant arm (``smap_core.maps.measure``), whose J* has no det.
    """
    from smap_core.maps.measure import singularity_of

    if singularity_of(robot) == "det":
        det = float(robot.det_generalized_jacobian(q))
        return f"det J*       {det:.6e}   (manipulability {abs(det):.6e})"
    return (f"sigma_min J* {float(robot.sigma_min(q)):.6e}   (manipulability sqrt(det J* J*^T) "
            f"{float(robot.manipulability(q)):.6e})")
