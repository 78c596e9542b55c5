"""When each client's GUI messages reach the server, for the explorer's latency timings.

``probe_for(server)`` registers (once per server) a handler for viser's
``GuiUpdateMessage`` on the server's websocket interface; it runs on the event loop as the
message is decoded, before viser hands the GUI callback to its thread pool, so a session's
latency (``Session.timings["latency"]``: arrival of a slider message to the readout it
caused being queued for sending) includes the time the callback waited for a thread.
"""

from __future__ import annotations

import threading
import time
import weakref
from typing import Any

try:  # viser's internal message type: another viser may not have it (the probe then falls back)
    from viser._messages import GuiUpdateMessage
except ImportError:  # pragma: no cover - another viser
    GuiUpdateMessage = None

_PROBES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


class LatencyProbe:
    """The arrival time (``time.perf_counter``) of each client's latest GUI update message."""

    def __init__(self, server: Any):
        self._arrivals: dict[int, float] = {}
        self.installed = False
        try:
            if GuiUpdateMessage is None:
                raise ImportError("viser._messages.GuiUpdateMessage")
            ws = server._websock_server
            ws.register_handler(GuiUpdateMessage, self._on_message)
            handlers = ws._incoming_handlers[GuiUpdateMessage]
            handlers.insert(0, handlers.pop())  # stamp before viser hands the callback to its thread pool
            self.installed = True
        except Exception:  # another viser: fall back to the callback's own time
            pass

    def _on_message(self, client_id: int, message: Any) -> None:
        self._arrivals[int(client_id)] = time.perf_counter()

    def arrival(self, client_id: int) -> float:
        """When the client's latest GUI update arrived (now, if the probe could not be installed)."""
        t = self._arrivals.get(int(client_id))
        now = time.perf_counter()
        return t if t is not None and now - t < 5.0 else now


def probe_for(server: Any) -> LatencyProbe:
    """The probe of ``server`` (a ``viser.ViserServer``), installed on first use."""
    with _LOCK:
        probe = _PROBES.get(server)
        if probe is None:
            probe = _PROBES[server] = LatencyProbe(server)
        return probe
