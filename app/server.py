"""``Explorer``: the viser server, the shared robot and maps, and one ``Session`` per client."""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import socket
import threading
import traceback
from pathlib import Path
from typing import Any

import viser

from app.logic.maps import MapEntry
from app.logic.worker import DelayedJobs, LatestWorker
from app.scene.robot_view import preload_urdf
from app.session import Session
from smap_core.errors import SmapError


INITIAL_CAMERA = ((1.2, -3.6, 2.1), (2.05, 0.0, 0.35))
"""(position, look_at) of the default camera, metres: the robot at the origin and the map
view (``app.scene.map_view.VIEW_ORIGIN``) framed in the left two thirds of the page."""


def check_port(host: str, port: int) -> None:
    """Refuse a port the server could not listen on, before viser tries (it would move to
    the next free port, or fail in its server thread and never return).

    ``SmapError`` for a port outside 0..65535 (0: the system picks a free one); ``OSError``
    when ``host`` cannot be resolved or ``(host, port)`` is in use.
    """
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise SmapError(f"port must be an integer in 1..65535 (or 0 for a free one), got {port!r}")
    if port == 0:
        return
    family, kind, proto, _, address = socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM,
                                                         flags=socket.AI_PASSIVE)[0]
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server will
        probe.bind(address)


TRIM_DELAY_S = 5.0
"""[s] After a client leaves, when the server gives the freed memory back (``trim_heap``)."""


def trim_heap() -> bool:
    """glibc's ``malloc_trim(0)``: the heap's free memory back to the system; False without glibc.

    A session's scene (meshes, the map's slice, messages) is megabytes of short-lived
    buffers; freed, they stay in the C heap, so a server whose clients come and go grows by
    about 0.4 MiB per session without it although nothing is retained
    (``benchmarks/trace_sessions.py``). ctypes releases the interpreter lock for the call.
    """
    global _LIBC
    if _LIBC is None:
        try:
            _LIBC = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            _LIBC.malloc_trim  # noqa: B018 - not glibc: no malloc_trim
        except (OSError, AttributeError):
            _LIBC = False
    if _LIBC is False:
        return False
    _LIBC.malloc_trim(0)
    return True


_LIBC = None


class Explorer:
    """The explorer's server: ``Explorer(entry, robot, port=0)`` serves until ``stop()``.

    Per-client GUI and scene are built in ``on_client_connect``; a disconnect stops the
    client's worker, playback and computation and never takes the server down.
    """

    def __init__(self, entry: MapEntry, robot: Any, *, host: str = "0.0.0.0", port: int = 8080,
                 visual: bool = False, verbose: bool = False):
        self.robot = robot
        self.entry = entry
        self.visual = visual
        self._maps: dict[str, MapEntry] = {}
        if entry.path is not None:
            self._maps[str(entry.path)] = entry
        self._maps_lock = threading.Lock()
        self.sessions: dict[int, Any] = {}
        self.errors: list[str] = []
        self._lock = threading.Lock()
        check_port(host, port)
        preload_urdf(str(robot.urdf_path), visual)  # yourdfpy's import and the URDF, beside the server's start
        self.server = viser.ViserServer(host=host, port=port, label="smap explorer", verbose=verbose)
        if port and self.port != port:  # taken between the check and the start: viser moved on
            self.server.stop()
            raise OSError(errno.EADDRINUSE, f"port {port} is in use")
        self.prover = LatestWorker("live-proofs", on_error=lambda exc: self.errors.append(f"a live proof: {exc!r}"))
        """The one thread of the readouts' live proofs (``app.gui.readout_panel``): one pending
        proof per session, the latest, the sessions in turn."""
        self.delayed = DelayedJobs("delayed-jobs", on_error=lambda exc: self.errors.append(f"a delayed job: {exc!r}"))
        """The one timer thread of the sessions' delayed jobs (the readout's proof at rest)."""
        self.server.gui.configure_theme(control_width="large", show_share_button=False, dark_mode=False)
        # Direct lights and a hemisphere fill, no environment map and no shadows: a browser
        # without a GPU builds an environment map's irradiance in about 5 s with the page
        # frozen, and shadow maps double each frame's work.
        self.server.scene.configure_environment_map(None)
        self.server.scene.configure_default_lights(True, cast_shadow=False)
        self.server.scene.add_light_hemisphere("/lights/fill", sky_color=(255, 255, 255), ground_color=(120, 120, 130),
                                               intensity=3.0)
        # the robot and the map view left of the control panel (which covers the right third of the page)
        self.server.initial_camera.position = INITIAL_CAMERA[0]
        self.server.initial_camera.look_at = INITIAL_CAMERA[1]
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        host = self.server.get_host()
        if host in ("0.0.0.0", "::", ""):
            host = "localhost"
        return f"http://{host}:{self.port}"

    def open_map(self, path: str | Path) -> MapEntry:
        """A map file for this robot, loaded once and shared by the clients."""
        key = str(Path(path).expanduser().resolve())
        with self._maps_lock:
            entry = self._maps.get(key)
        if entry is not None and entry.path is not None and entry.path.exists():
            return entry
        entry = MapEntry.open(path, self.robot)
        with self._maps_lock:
            self._maps[key] = entry
        return entry

    def _on_connect(self, client: Any) -> None:
        try:
            session = Session(client, self, self.entry)
        except Exception as exc:  # a failing client must not take the server down
            self.errors.append("".join(traceback.format_exception(exc)))
            try:
                client.add_notification("Error", f"the explorer failed to start for this tab: {exc}", color="red")
            except Exception:
                pass
            return
        with self._lock:
            self.sessions[client.client_id] = session

    def _on_disconnect(self, client: Any) -> None:
        with self._lock:
            session = self.sessions.pop(client.client_id, None)
        if session is not None:
            try:
                session.close()
            except Exception as exc:
                self.errors.append(f"closing client {client.client_id}: {exc}")
            # once the session's last job has ended and its scene is freed, give the C heap's
            # free memory back (several disconnects share one trim)
            if not self.delayed.waiting("trim-heap"):
                self.delayed.schedule("trim-heap", TRIM_DELAY_S, trim_heap)

    def stop(self) -> None:
        with self._lock:
            sessions = list(self.sessions.values())
            self.sessions.clear()
        for s in sessions:
            try:
                s.close()
            except Exception:
                pass
        self.delayed.stop()
        self.prover.stop()
        self.server.stop()
