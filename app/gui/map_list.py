"""The Map tab's list of maps (shipped and computed in this session) and its Screenshot button.

* ``shipped_maps()``: the ``*.h5`` files of ``app.logic.maps.DATA_DIR``, the maps shipped with the
  package.
* ``MapList``: a dropdown of the shipped maps, the maps computed in this browser session
  (kept in memory) and the files saved from it; "Open selected" shows any of them
  (a map for another robot is refused with a notification, as by "Open").
* ``take_screenshot``: the 3-D view as this client renders it (viser's
  ``client.get_render``, PNG), composited on white and written to ``screenshot_dir()``:
  ``$SMAP_SCREENSHOT_DIR`` if set, else ``smap-screenshots/`` in the server's working
  directory.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from app.logic.maps import DATA_DIR, MapEntry


def shipped_maps() -> list[Path]:
    """The shipped map files (``DATA_DIR/*.h5``), sorted by name."""
    return sorted(DATA_DIR.glob("*.h5")) if DATA_DIR.is_dir() else []


def screenshot_dir() -> Path:
    """Where the Screenshot button writes: ``$SMAP_SCREENSHOT_DIR`` or ``./smap-screenshots``."""
    return Path(os.environ.get("SMAP_SCREENSHOT_DIR", "smap-screenshots")).expanduser().resolve()


def take_screenshot(client: Any, folder: Path | None = None, *, timeout: float = 30.0) -> Path:
    """Render the client's current view (its canvas size) to a PNG under ``folder``; returns the path."""
    folder = screenshot_dir() if folder is None else Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    h = int(getattr(client.camera, "image_height", 0) or 720)
    w = int(getattr(client.camera, "image_width", 0) or 1280)
    rgba = np.asarray(client.get_render(h, w, transport_format="png", timeout=timeout))
    if rgba.ndim == 3 and rgba.shape[-1] == 4:  # transparent background: put it on white
        alpha = rgba[..., 3:4].astype(np.float64) / 255.0
        rgb = rgba[..., :3].astype(np.float64) * alpha + 255.0 * (1.0 - alpha)
        rgba = np.round(rgb).astype(np.uint8)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = folder / f"explorer-{stamp}-client{client.client_id}.png"
    k = 1
    while path.exists():
        path = folder / f"explorer-{stamp}-client{client.client_id}-{k}.png"
        k += 1
    tmp = path.with_suffix(".tmp.png")
    Image.fromarray(rgba).save(tmp)
    tmp.replace(path)  # nothing half-written under the final name
    return path


class MapList:
    """Dropdown of the maps this session can show, and "Open selected"."""

    def __init__(self, session: Any):
        self.s = session
        gui = session.client.gui
        self.saved: list[Path] = []
        self._labels: dict[str, Any] = {}
        self.dropdown = gui.add_dropdown("maps", options=["-"], initial_value="-",
                                         hint="shipped maps (data/), maps computed in this session, files saved from it")
        open_button = gui.add_button("Open selected")
        open_button.on_click(lambda _: self.s.worker.submit("open", self.open_selected))
        self.refresh()

    def options(self) -> dict[str, Any]:
        """Label -> a Path (a file) or a MapEntry (a map computed in this session), in display order."""
        out: dict[str, Any] = {}
        for p in shipped_maps():
            out[f"shipped: {p.name}"] = p
        for k, e in enumerate(self.s.computed, 1):
            out[f"computed #{k}: {len(e.smap):,} boxes"] = e
        for p in self.saved:
            out[f"saved: {p}"] = p
        return out

    def refresh(self) -> None:
        opts = self.options()
        self._labels = opts
        labels = list(opts) or ["-"]
        current = self.dropdown.value
        self.dropdown.options = labels
        self.dropdown.value = current if current in labels else self._label_of(self.s.entry, labels)

    def _label_of(self, entry: MapEntry, labels: list[str]) -> str:
        for label, target in self._labels.items():
            if target is entry or (isinstance(target, Path) and entry.path is not None
                                   and target.resolve() == Path(entry.path).resolve()):
                return label
        return labels[0]

    def open_selected(self) -> None:
        target = self._labels.get(self.dropdown.value)
        if target is None:
            return
        if isinstance(target, MapEntry):
            self.s.set_map(target)
            self.s.notify("Open map", f"{target.name}: {len(target.smap):,} boxes")
            return
        try:
            entry = self.s.explorer.open_map(target)
        except Exception as exc:  # SmapError: foreign or for another robot
            self.s.notify("Open map", str(exc).splitlines()[0], color="red")
            return
        self.s.set_map(entry)
        self.s.notify("Open map", f"{entry.name}: {len(entry.smap):,} boxes")
