"""The smap explorer: a viser web app showing the robot, slices of an S-Map, live distances,
the planner's steps, and maps computed in a background process.

Run it with ``smap-explorer`` or ``python -m app`` (docs/explorer.md).  The library
(``smap_core``) never imports viser; everything that does lives here, in layers
(docs/architecture.md, checked by tests/test_layers.py): ``app.logic`` (viser-free: slicing,
the readout, poses, the per-client worker, map entries), ``app.jobs`` (background
computations), ``app.scene`` (the robot and map views), ``app.review`` (the static review
folder), ``app.gui`` (the panels), and on top ``app.session`` (one client),
``app.server`` (the viser server) and ``app.__main__`` (the command).
"""

from __future__ import annotations

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """The ``smap-explorer`` entry point (see ``app.__main__``)."""
    from app.__main__ import main as _main  # lazy: importing app.__main__ here would load it twice under python -m app

    return _main(argv)
