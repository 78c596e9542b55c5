""""Export review": the review folder (``app.review.writer``) of the current view, from the Map tab.

It writes what ``smap-explorer review`` writes, for the open map, the current configuration
(robot and slice values), the view's axes and half-thickness, and the planner's last run
with its baseline when there is one; on a thread of its own, so the view stays live.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from app.review.writer import write_review


class ReviewPanel:
    """A folder name and the "Export review" button."""

    def __init__(self, session: Any):
        self.s = session
        gui = session.client.gui
        self._thread: threading.Thread | None = None
        self.last: Any = None
        """The ``ReviewResult`` of the last export (None before)."""
        with gui.add_folder("Export review"):
            self.folder = gui.add_text("review folder", initial_value=str(Path.cwd() / "review"),
                                       hint="a new or empty folder (or an earlier review); serve it with python -m http.server")
            self.button = gui.add_button("Export review", hint="3-D playback, figures and provenance, as a static folder")
            self.button.on_click(lambda _: self.export())
            self.status_md = gui.add_markdown("")

    def export(self) -> None:
        if self._thread is not None and self._thread.is_alive():
            return
        self.button.disabled = True
        self.status_md.content = "writing the review..."
        self._thread = threading.Thread(target=self._export, name="review-export", daemon=True)
        self._thread.start()

    def _export(self) -> None:
        s = self.s
        try:
            with s.lock:
                q, axes, h = s.q.copy(), s.slice.axes, float(s.slice.half_thickness)
                entry = s.entry
            planner = getattr(s, "planner", None)
            plans = None
            if planner is not None and planner.result is not None:
                plans = (planner.result, planner.baseline)
            target = Path(self.folder.value.strip()).expanduser()
            res = write_review(entry.smap, s.robot, target, q0=q, axes=axes, half_thickness=h, plans=plans,
                               map_name=entry.name)
            self.last = res
            self.status_md.content = (f"wrote `{res.folder}` ({len(res.files)} files, {res.frames} animation frames, "
                                      f"{res.seconds:.1f} s): `python -m http.server -d {res.folder}`")
            s.notify("Export review", f"wrote {res.folder}")
        except Exception as exc:  # SmapError and OS errors: one line
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            self.status_md.content = f"export failed: {msg}"
            s.notify("Export review", msg, color="red")
        finally:
            try:
                self.button.disabled = False
            except Exception:
                pass
