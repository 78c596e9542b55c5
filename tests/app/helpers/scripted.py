"""Clients that speak viser's websocket protocol without a browser (no rendering): for tests of
many clients, and for ``benchmarks/bench_explorer.py --scripted``.

A client connects with viser's subprotocol, sends a camera (viser counts a client from its
first camera message), drains whatever the server sends, and may send ``GuiUpdateMessage``s
for the handles of its own session, as a browser's slider does.
"""

from __future__ import annotations

import asyncio
import os
from typing import Any

import msgspec
import viser
import websockets
from viser._messages import GuiUpdateMessage, ViewerCameraMessage


async def open_socket(port: int) -> tuple[Any, asyncio.Task]:
    """A websocket to the viser server on ``port`` that has sent its first camera message (viser
    counts a client from it), and the task draining what the server sends."""
    ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None)

    async def drain() -> None:
        try:
            async for _ in ws:
                pass
        except websockets.ConnectionClosed:
            pass

    drainer = asyncio.create_task(drain())
    camera = ViewerCameraMessage((1.0, 0.0, 0.0, 0.0), (0.1, -2.7, 1.8), 1.0, 0.01, 100.0, 500, 800,
                                 (1.25, 0.0, 0.45), (0.0, 0.0, 1.0))
    await ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
    return ws, drainer


class ScriptedClient:
    """One websocket client of an ``app.server.Explorer``; ``session`` is its server-side ``Session``."""

    def __init__(self, ws: Any, drainer: asyncio.Task, session: Any):
        self.ws, self._drainer, self.session = ws, drainer, session

    @classmethod
    async def connect(cls, explorer: Any, *, timeout: float = 60.0) -> ScriptedClient:
        """Connect, and return once the explorer has built this client's session."""
        before = set(explorer.sessions)
        ws, drainer = await open_socket(explorer.port)
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while not (new := sorted(set(explorer.sessions) - before)):
            if loop.time() > deadline:
                raise TimeoutError(f"no session for the scripted client after {timeout:.0f} s")
            await asyncio.sleep(0.05)
        return cls(ws, drainer, explorer.sessions[new[0]])

    async def ready(self, timeout: float = 60.0) -> None:
        """Wait for the session's first readout (its GUI and scene are built, the first pose drawn)."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while self.session.last_readout is None:
            if loop.time() > deadline:
                raise TimeoutError(f"no first readout after {timeout:.0f} s")
            await asyncio.sleep(0.05)

    async def set_value(self, handle: Any, value: Any) -> None:
        """Send the update a browser sends when the user moves ``handle`` (a GUI handle of this session)."""
        msg = GuiUpdateMessage(handle._impl.uuid, {"value": value}).as_serializable_dict()
        await self.ws.send(msgspec.msgpack.encode(msg))

    async def close(self) -> None:
        """Leave, as a closed tab does."""
        self._drainer.cancel()
        await self.ws.close()


def rss_bytes(pid: int | None = None) -> int:
    """Resident set size of a process (this one by default), bytes, from /proc."""
    with open(f"/proc/{pid or os.getpid()}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
