"""The Readout folder: the live numbers (``app.logic.readout``) and the certified interval
``[r_lo, r_hi]`` of the on-demand proofs (``app.logic.certified``), with the proof's time,
and the proven ball in the map view (``app.scene.proof_view``).

Each readout job (the session's worker, key ``"pose"``) carries the last proof over when the
configuration moved less than half its ``r_lo`` (``app.logic.certified.carry``: the triangle
inequality, no new proof), else certifies with ``LIVE_BUDGET`` boxes; once the configuration has rested ``REST_DELAY_S`` the panel queues a proof with
``REST_BUDGET`` boxes (key ``"certify-rest"``), dropped if the configuration moved, so a
drag never waits for the larger proof.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import deque
from typing import Any

import numpy as np

from app.logic.certified import LIVE_BUDGET, REST_BUDGET, CertifiedReadout, carry, certify_at, searched_joints
from app.scene.proof_view import ProofView

REST_DELAY_S = 0.35
"""Seconds without a move before the larger proof runs."""


class ReadoutPanel:
    """The readout markdown, the certificate behind it and the proven ball, for one session."""

    def __init__(self, session: Any):
        self.s = session
        self.md = session.client.gui.add_markdown("computing...")
        self.proof = ProofView(session.map_view)
        self.cert: CertifiedReadout | None = None
        self.searched = searched_joints(session.robot)
        self.show_ball = session.client.gui.add_checkbox(
            "show the proven ball", initial_value=True,
            hint="every configuration within r_lo of the current one is proven non-singular")
        self.show_ball.on_update(lambda _: self.s.worker.submit("ball", self.draw_ball))
        self.seconds: deque = deque(maxlen=500)
        """The live proofs' own times, s."""
        self._table = self._after = ""
        self.rest_seconds = float("nan")
        """The last proof at rest's own time, s."""
        self._timer: threading.Timer | None = None
        self._moved = 0
        """Counts the configurations certified live (a rest proof is for the latest only)."""

    def certify(self, q: np.ndarray, *, budget: int = LIVE_BUDGET, local: bool = True) -> CertifiedReadout | None:
        """The certificate at ``q`` (on the worker); None when the proof failed (the message is notified)."""
        try:
            c = certify_at(self.s.robot, q, cache=self.s.entry.cache, budget=budget, local=local)
        except Exception as exc:  # SmapError on a configuration the proof refuses: one line, the readout goes on
            self.s.notify("Certificate", str(exc).splitlines()[0] if str(exc) else type(exc).__name__, color="red")
            return None
        return c

    def show(self, table: str, after: str, q: np.ndarray, *, live: bool = True) -> None:
        """Certify at ``q`` live, draw the ball and show ``table`` (the readout's rows, to which
        the interval's are added) and then ``after``."""
        inside = bool(np.all((q >= self.s.robot.lower) & (q <= self.s.robot.upper)))
        c = carry(self.cert, q, self.searched) if inside else None  # a small move: the last proof covers it
        if c is None:
            c = self.certify(q)
            if c is not None:
                self.seconds.append(c.seconds)
        else:
            self.seconds.append(0.0)
        self.cert = c
        self._table, self._after = table, after
        self._render()
        self.draw_ball()
        if live:
            self._moved += 1
            self._schedule_rest(self._moved)

    def _render(self) -> None:
        c = self.cert
        rows = c.markdown_rows() if c is not None else "| certified interval | the proof failed |\n"
        self.md.content = self._table.rstrip("\n") + "\n" + rows + self._after

    def draw_ball(self) -> None:
        c = self.cert
        if c is None or not c.inside or not bool(self.show_ball.value):
            self.proof.set_ball(None, 0.0)
        else:
            self.proof.set_ball(c.q, c.r_lo)

    def interval_text(self) -> str:
        """The interval in one cell (the gizmo's readout)."""
        c = self.cert
        if c is None:
            return "-"
        if not c.inside:
            return "outside the joint limits: nothing is certified"
        hi = "none proven" if c.r_hi is None else f"{c.r_hi:.4f}"
        return f"[`{c.r_lo:.4f}`, `{hi}`] rad ({c.seconds * 1e3:.0f} ms)"

    # ------------------------------------------------------------------ the larger proof at rest
    def _schedule_rest(self, stamp: int) -> None:
        if self._timer is not None:
            self._timer.cancel()
        self._timer = threading.Timer(REST_DELAY_S, lambda: self.s.worker.submit("certify-rest", lambda: self._rest(stamp)))
        self._timer.daemon = True
        self._timer.start()

    def _rest(self, stamp: int) -> None:
        s = self.s
        if s.closed or stamp != self._moved or s.worker.pending("pose", "ik"):
            return  # moved meanwhile: the next readout certifies live and schedules its own
        c0 = self.cert
        if c0 is None or not c0.inside or (c0.budget >= REST_BUDGET and c0.carried == 0.0):
            return
        t0 = time.perf_counter()
        c = self.certify(c0.q, budget=REST_BUDGET, local=False)
        if c is None or stamp != self._moved:
            return
        his = [h for h in (c.r_hi, c0.r_hi) if h is not None]  # both certificates hold: the larger r_lo, the smaller r_hi
        self.cert = dataclasses.replace(c if c.r_lo >= c0.r_lo else c0, r_hi=min(his) if his else None)
        self._render()
        self.draw_ball()
        self.rest_seconds = time.perf_counter() - t0

    def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
