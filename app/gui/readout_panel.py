"""The Readout folder: the live numbers (``app.logic.readout``) and the certified interval
``[r_lo, r_hi]`` of the on-demand proofs (``app.logic.certified``), with the proof's time,
and the proven ball in the map view (``app.scene.proof_view``).

The readout never waits for a proof. Each readout job (the session's worker, key
``"pose"``) carries the last certificate over when the configuration moved less than half
its ``r_lo`` (``app.logic.certified.carry``: the triangle inequality, no new proof) and
shows it at once; otherwise it shows "proving" and hands the proof (``LIVE_BUDGET``
boxes) to the explorer's one prover thread (``Explorer.prover``: one pending proof per
session, the latest, the sessions in turn), whose result the session's worker then shows
(or carries to where the configuration has moved since). So the numbers follow the
slider whatever the number of clients, and the proofs share one thread: their compiled
kernels release the interpreter lock, so they run beside the readouts rather than between
them. Once the configuration has rested ``REST_DELAY_S`` a proof with ``REST_BUDGET``
boxes is queued the same way, dropped if the configuration moved.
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
        """The certificate shown: at the current configuration (None while it is being proven)."""
        self.basis: CertifiedReadout | None = None
        """The latest proof inside the limits, at its own configuration: what ``carry`` starts from."""
        self._key = f"readout-{id(self)}"
        """This session's key on the explorer's prover (one pending proof per session)."""
        self._lock = threading.Lock()
        self._q: np.ndarray | None = None
        self._rested = -1
        """The configuration (its count) last proven at rest."""
        self.searched = searched_joints(session.robot)
        self.show_ball = session.client.gui.add_checkbox(
            "show the proven ball", initial_value=True,
            hint="every configuration within r_lo of the current one is proven non-singular")
        self.show_ball.on_update(lambda _: self.s.worker.submit("ball", self.draw_ball))
        self.seconds: deque = deque(maxlen=500)
        """The live proofs' own times, s (0 for a carried certificate)."""
        self.latency: deque = deque(maxlen=5000)
        """From a GUI message's arrival to the certificate at its configuration being shown, s
        (a configuration whose proof a later move replaced has none)."""
        self._table = self._after = ""
        self.rest_seconds = float("nan")
        """The last proof at rest's own time, s."""
        self._moved = 0
        """Counts the configurations certified live (a rest proof is for the latest only)."""

    def certify(self, q: np.ndarray, *, budget: int = LIVE_BUDGET, local: bool = True) -> CertifiedReadout | None:
        """The certificate at ``q``; None when the proof failed (the message is notified)."""
        try:
            c = certify_at(self.s.robot, q, cache=self.s.entry.cache, budget=budget, local=local)
        except Exception as exc:  # SmapError on a configuration the proof refuses: one line, the readout goes on
            self.s.notify("Certificate", str(exc).splitlines()[0] if str(exc) else type(exc).__name__, color="red")
            return None
        return c

    def show_readout(self, r: Any, q: np.ndarray, base: Any, amplification: float, *, placeholder: bool,
                     indexing: bool, arrived: float | None = None) -> None:
        """Show the readout ``r`` (``app.logic.readout``) at ``q``, with the gizmo's rate
        amplification and the spacecraft's position ``base.position``, and the certificate (``show``)."""
        text = r.markdown(indexing=indexing, no_map=placeholder)
        if np.isfinite(amplification):
            text += f"| rate amplification (gizmo) | `{amplification:.2f}` |\n"
        pos = ", ".join(f"{x:+.3f}" for x in base.position)
        self.show(text, f"\nspacecraft position ({pos}) m\n\nreadout computed in {r.seconds * 1e3:.2f} ms", q,
                  arrived=arrived)

    def show(self, table: str, after: str, q: np.ndarray, *, arrived: float | None = None) -> None:
        """Show ``table`` (the readout's rows, to which the interval's are added) and then
        ``after``, with the certificate at ``q`` when the last one carries to it, else
        "proving" while the prover certifies ``q`` (on the session's worker; never waits for
        a proof). ``arrived``: when the GUI message behind this readout reached the server
        (``time.perf_counter()``), for the certificate's latency."""
        q = np.asarray(q, dtype=np.float64).copy()
        inside = bool(np.all((q >= self.s.robot.lower) & (q <= self.s.robot.upper)))
        with self._lock:
            self._moved += 1
            stamp = self._moved
            self._q = q
        c = carry(self.basis, q, self.searched) if inside else None  # a small move: the last proof covers it
        if not inside:
            c = self.certify(q)  # outside the limits: nothing is certified (no proof runs)
        if c is not None:
            self.seconds.append(0.0)
            self._shown(c, arrived)
        else:
            self.cert = None
            self.s.explorer.prover.submit(self._key, lambda: self._prove(q, stamp, arrived, rest=False))
        self._table, self._after = table, after
        self._render()
        self.draw_ball()
        if c is not None:
            self._schedule_rest(stamp)

    def _shown(self, c: CertifiedReadout, arrived: float | None) -> None:
        self.cert = c
        if c.inside and (c.carried == 0.0 or self.basis is None):
            self.basis = c  # carry from the proof itself, not from what it implied elsewhere
        if arrived is not None:
            self.latency.append(time.perf_counter() - arrived)

    def _prove(self, q: np.ndarray, stamp: int, arrived: float | None, *, rest: bool) -> None:
        """On the prover thread: certify ``q`` (live, or at rest with the larger budget over the
        whole joint limits) and hand the result to the session's worker."""
        if self.s.closed:
            return
        c = self.certify(q, budget=REST_BUDGET, local=False) if rest else self.certify(q)
        if c is None or self.s.closed:
            return
        if rest:
            self.rest_seconds = c.seconds
        else:
            self.seconds.append(c.seconds)
        self.s.worker.submit("certified", lambda: self._apply(c, stamp, arrived, rest))

    def _apply(self, c: CertifiedReadout, stamp: int, arrived: float | None, rest: bool) -> None:
        """On the session's worker: show the proof of configuration ``stamp`` if it is still
        the current one; else carry it to the current one when it reaches (it is a true
        certificate at its own configuration either way)."""
        with self._lock:
            current, q = stamp == self._moved, self._q
        old = self.cert
        if current:
            if rest and old is not None and old.inside:  # a proof at rest: both certificates hold
                his = [h for h in (c.r_hi, old.r_hi) if h is not None]
                c = dataclasses.replace(c if c.r_lo >= old.r_lo else old, r_hi=min(his) if his else None)
                arrived = None
            self._shown(c, arrived)
        else:
            self.basis = c  # the latest proof: the nearest to where the configuration is
            if old is not None:
                return
            cc = carry(c, q, self.searched)
            if cc is None:
                return
            self.cert = cc
        self._render()
        self.draw_ball()
        if current and rest:
            self._rested = stamp
        elif current:
            self._schedule_rest(stamp)

    def _render(self) -> None:
        c = self.cert
        if c is not None:
            rows = c.markdown_rows()
        else:
            rows = "| certified interval [r_lo, r_hi] | proving... |\n"
        self.md.content = self._table.rstrip("\n") + "\n" + rows + self._after

    def draw_ball(self) -> None:
        """The proven ball of the certificate shown (while proving, the last one: still proven at its centre)."""
        c = self.cert if self.cert is not None else self.basis
        if c is None or not c.inside or not bool(self.show_ball.value):
            self.proof.set_ball(None, 0.0)
        else:
            self.proof.set_ball(c.q, c.r_lo)

    def interval_text(self) -> str:
        """The interval in one cell (the gizmo's readout)."""
        c = self.cert
        if c is None:
            return "proving..."
        if not c.inside:
            return "outside the joint limits: nothing is certified"
        hi = "none proven" if c.r_hi is None else f"{c.r_hi:.4f}"
        return f"[`{c.r_lo:.4f}`, `{hi}`] rad ({c.seconds * 1e3:.0f} ms)"

    # ------------------------------------------------------------------ the larger proof at rest
    def _schedule_rest(self, stamp: int) -> None:
        self.s.explorer.delayed.schedule(self._key, REST_DELAY_S, lambda: self._rest(stamp))

    def _rest(self, stamp: int) -> None:
        s = self.s
        c0 = self.cert
        if s.closed or stamp != self._moved or c0 is None or not c0.inside or self._rested == stamp:
            return  # moved meanwhile (the next readout schedules its own), or proven at rest already
        q = c0.q.copy()
        s.explorer.prover.submit(self._key, lambda: self._prove(q, stamp, None, rest=True))

    def close(self) -> None:
        self.s.explorer.delayed.cancel(self._key)
        self.s.explorer.prover.discard(self._key)
