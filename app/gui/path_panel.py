""""Certify path": the path certificate (``smap_core.certify.certify_path`` through
``app.logic.certified.certify_polyline``) on a polyline the session holds (the planner's
result, the gizmo's recorded motion), on a thread of its own so the readout stays live; the
verdict is drawn along the path in the map view (``/map/certified/<name>``: green free, red
crosses, orange undecided, a marker at the proven crossing or where the proof ran out).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from app.logic.certified import DEFAULT_MARGIN, VERDICT_RGB, PathVerdict, certify_polyline
from smap_core.maps.palette import css_color


class PathCertifier:
    """Margin, "Certify path" and the verdict for one source of paths."""

    def __init__(self, session: Any, name: str, path: Callable[[], np.ndarray | None], *, label: str = "Certify path"):
        self.s = session
        self.name = name
        self._path = path
        gui = session.client.gui
        self.margin = gui.add_number(f"{name} margin [rad]", initial_value=DEFAULT_MARGIN, min=1e-6, step=0.005,
                                     hint="the tube's radius: every configuration within it of the path must be proven regular")
        self.button = gui.add_button(label, hint="prove the path free, crossing a singular configuration, or say where the proof ran out")
        self.button.on_click(lambda _: self.start())
        legend = ", ".join(f"<span style='color:{css_color(rgb)}'>&#9632;</span> {v}" for v, rgb in VERDICT_RGB.items())
        self.md = gui.add_markdown("")
        self.legend = gui.add_html(f"<div style='font-size:0.8em;padding:0 0.5em'>path verdict: {legend}</div>")
        self.verdict: PathVerdict | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is not None and self._thread.is_alive():
            return
        path = self._path()
        if path is None or len(path) < 2:
            self.md.content = "no path to certify yet"
            return
        self.button.disabled = True
        self.md.content = f"certifying {len(path)} waypoints..."
        self._thread = threading.Thread(target=self._run, args=(np.asarray(path, dtype=np.float64),),
                                        name=f"certify-{self.name}", daemon=True)
        self._thread.start()

    def _run(self, path: np.ndarray) -> None:
        try:
            v = certify_polyline(self.s.robot, path, float(self.margin.value), cache=self.s.entry.cache)
            self.verdict = v
            self.md.content = v.markdown()
            self.s.worker.submit(f"path-{self.name}", self.redraw)
        except Exception as exc:  # SmapError (a bad margin, a bad path): one line
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            self.md.content = f"path certificate: {msg}"
        finally:
            try:
                self.button.disabled = False
            except Exception:
                pass

    def wait(self, timeout: float = 60.0) -> bool:
        t = self._thread
        if t is not None:
            t.join(timeout)
        return t is None or not t.is_alive()

    def redraw(self) -> None:
        """Draw the verdict in the map view (the session's worker)."""
        self.s.readout.proof.set_path(self.name, self.verdict)

    def clear(self) -> None:
        self.verdict = None
        self.md.content = ""
        self.s.worker.submit(f"path-{self.name}", self.redraw)
