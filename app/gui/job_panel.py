"""What a panel running a background computation shares: Start / Cancel, progress, the job's ends.

``JobPanel`` holds the controls (a start and a cancel button, a progress bar, a status
line) and the job (``app.jobs.compute_job.ComputeJob``): ``run`` starts it, progress goes to
the bar and the status line, and exactly one of the three ends follows: the result
(``finished``, which a subclass defines: it loads the saved map and says what to show),
an error (one line in the status and a red notification) or a cancel.  A client that went
away stops its job at the next message.  The Compute tab (``app.gui.compute_panel.ComputePanel``) and
"Refine here" (``app.gui.refine_panel.RefinePanel``) are its two subclasses.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.jobs.compute_job import BoxBatch, ComputeJob, JobProgress
from smap_core.engine.request import MapRequest


def one_line(exc: BaseException) -> str:
    """An exception as the one line a panel shows."""
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


class JobPanel:
    """A background computation's controls and callbacks; subclasses define ``finished``."""

    title = "Compute"
    """Title of the panel's notifications."""
    failed = "compute failed"
    cancelled = "cancelled"
    """Status line after a cancel."""
    cancelled_note = "computation cancelled"
    """Notification after a cancel from the button."""
    progress_prefix = ""

    def __init__(self, session: Any):
        self.s = session
        self.job: ComputeJob | None = None

    def add_controls(self, gui: Any, start: str, cancel: str, status: str, *, start_hint: str | None = None) -> None:
        """The start and cancel buttons, the progress bar and the status line."""
        self.start_button = gui.add_button(start, color="green", hint=start_hint)
        self.start_button.on_click(lambda _: self.start())
        self.cancel_button = gui.add_button(cancel, color="red", disabled=True)
        self.cancel_button.on_click(lambda _: self.cancel(notify=True))
        self.progress = gui.add_progress_bar(0.0, animated=False)
        self.status_md = gui.add_markdown(status)

    @property
    def running(self) -> bool:
        return self.job is not None and self.job.running

    def start(self) -> None:  # pragma: no cover - each panel validates its own inputs
        raise NotImplementedError

    def refuse(self, message: str, prefix: str) -> None:
        """Bad input: one line in the status and a red notification; nothing starts."""
        self.status_md.content = f"{prefix}: {message}"
        self.s.notify(self.title, message, color="red")

    def run(self, request: MapRequest, backend: str, starting: str, *,
            on_boxes: Callable[[BoxBatch], None] | None = None) -> None:
        """Start ``compute_map(request, backend=backend)`` in the background process."""
        self.start_button.disabled = True
        self.cancel_button.disabled = False
        self.progress.value = 0.0
        self.progress.animated = True
        self.status_md.content = starting
        self.job = ComputeJob(request, backend, on_progress=self._on_progress, on_done=self._on_done,
                              on_error=self._on_error, on_cancel=self._on_cancel, on_boxes=on_boxes)

    def progress_text(self, p: JobProgress) -> str:
        return self.progress_prefix + p.text()

    def _on_progress(self, p: JobProgress) -> None:
        if self.s.closed:  # the client went away: stop computing for it
            self.cancel()
            return
        self.progress.value = 100.0 * p.fraction
        self.status_md.content = self.progress_text(p)

    def _finish(self, text: str) -> None:
        if self.s.closed:  # the client went away: nothing to show
            return
        self.progress.animated = False
        self.start_button.disabled = False
        self.cancel_button.disabled = True
        self.status_md.content = text

    def finished(self, path: Path) -> tuple[str, Callable[[], None]]:  # pragma: no cover - abstract
        """Load the saved map at ``path``: the status line, and what to do with it (skipped if the client left).

        An exception is reported as the job's error.
        """
        raise NotImplementedError

    def _on_done(self, path: Path) -> None:
        try:
            text, apply = self.finished(path)
        except Exception as exc:
            self._on_error(one_line(exc))
            return
        finally:
            path.unlink(missing_ok=True)
        self.progress.value = 100.0
        self._finish(text)
        if not self.s.closed:
            apply()

    def _on_error(self, message: str) -> None:
        self._finish(f"{self.failed}: {message}")
        self.s.notify(self.title, message, color="red")

    def _on_cancel(self) -> None:
        self._finish(self.cancelled)

    def cancel(self, notify: bool = False) -> None:
        """Stop the job (returns when it is gone)."""
        job = self.job
        if job is not None and job.running:
            job.cancel()
            if notify:
                self.s.notify(self.title, self.cancelled_note)
