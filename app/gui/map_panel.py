"""The Map tab: the list of maps (shipped, computed in this session, saved), open and save map
files, the Screenshot button (``app.gui.map_list``), "Refine here" (``app.gui.refine_panel``)
and "Export review" (``app.gui.review_panel``).
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from app.gui.map_list import MapList, take_screenshot
from app.gui.refine_panel import RefinePanel
from app.gui.review_panel import ReviewPanel
from app.logic.maps import MapEntry


class MapFilePanel:
    """The map list, open a map file from the server's disk, save the current map, screenshots."""

    def __init__(self, session: Any):
        self.s = session
        gui = session.client.gui
        self.info = gui.add_markdown("")
        self.list = MapList(session)
        self.path = gui.add_text("map file", initial_value=str(session.entry.path or ""))
        open_button = gui.add_button("Open")
        open_button.on_click(lambda _: self.s.worker.submit("open", self.open))
        self.save_path = gui.add_text("save as", initial_value="")
        save_button = gui.add_button("Save")
        save_button.on_click(lambda _: self.s.worker.submit("save", self.save))
        shot = gui.add_button("Screenshot", hint="save a PNG of the 3-D view (app.gui.map_list.screenshot_dir)")
        shot.on_click(lambda _: threading.Thread(target=self.screenshot, name="screenshot", daemon=True).start())
        self.shot_md = gui.add_markdown("")
        self.last_screenshot: Path | None = None
        self.refine, self.review = RefinePanel(session), ReviewPanel(session)

    def show(self, entry: MapEntry) -> None:
        self.info.content = entry.describe()
        self.list.refresh()
        if entry.path is not None:
            self.path.value = str(entry.path)

    def open(self) -> None:
        try:
            entry = self.s.explorer.open_map(self.path.value)
        except Exception as exc:  # SmapError: a missing, foreign or other-robot map
            self.s.notify("Open map", str(exc).splitlines()[0], color="red")
            return
        self.s.set_map(entry)
        self.s.notify("Open map", f"{entry.name}: {len(entry.smap):,} boxes")

    def save(self) -> None:
        target = self.save_path.value.strip()
        if not target:
            self.s.notify("Save map", "type a file name in 'save as'", color="red")
            return
        try:
            self.s.entry.smap.save(Path(target).expanduser())
        except Exception as exc:
            self.s.notify("Save map", str(exc).splitlines()[0], color="red")
            return
        saved = Path(target).expanduser().resolve()
        if saved not in self.list.saved:
            self.list.saved.append(saved)
        self.list.refresh()
        self.s.notify("Save map", f"saved {len(self.s.entry.smap):,} boxes to {target}")

    def screenshot(self) -> None:
        """Save the 3-D view as this browser renders it (a thread: the render waits for the client)."""
        self.shot_md.content = "rendering..."
        try:
            path = take_screenshot(self.s.client)
        except Exception as exc:
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            self.shot_md.content = f"screenshot failed: {msg}"
            self.s.notify("Screenshot", msg, color="red")
            return
        self.last_screenshot = path
        self.shot_md.content = f"saved `{path}`"
        self.s.notify("Screenshot", f"saved {path}")
