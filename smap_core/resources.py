"""Where the shipped files are: robot specs, scenarios and maps, from a source tree or a wheel.

The repository keeps them in two top-level folders, ``assets/`` (``robots/*.toml``,
``scenarios/*.toml``) and ``data/`` (the bundled maps ``*.h5`` and their ``README.md``).
A wheel ships the same folders inside the package, as ``smap_core/assets`` and
``smap_core/data`` (pyproject.toml maps the packages ``smap_core.assets`` and
``smap_core.data`` onto those folders with setuptools' ``package-dir``). ``shipped``
looks first inside the package (an installed wheel, found with ``importlib.resources``),
then beside it (the source tree: running with the repository on ``sys.path``, or an
editable install, whose ``smap_core`` is the repository's folder).

The robot specs name their URDF as ``erd:...``, a file of the ``example-robot-data``
package (a dependency), so no URDF is shipped here; a spec's relative URDF path is
resolved against the spec's own folder, wherever that is.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path
from typing import Literal

Shipped = Literal["assets", "data"]


def shipped(name: Shipped) -> Path:
    """The folder ``assets`` or ``data``: in the installed package, else in the source tree.

    Returns the source tree's path (which may not exist) when neither is found, so that a
    caller's "file not found" names the place it looked.
    """
    if name not in ("assets", "data"):
        raise ValueError(f"shipped folder: expected 'assets' or 'data', got {name!r}")
    inside = importlib.resources.files("smap_core").joinpath(name)
    if isinstance(inside, Path) and inside.is_dir():
        return inside
    return Path(__file__).resolve().parent.parent / name
