"""Scripted websocket clients in a process of their own, as real clients are (browsers on other
machines): the server's process then does only the server's work. For
``benchmarks/bench_explorer.py --scripted --client-process``.

The process is driven over its stdin and stdout, one line per message:

* it connects one client at a time and prints ``joined K`` once the client sent its first
  camera message; the parent finds the new session and answers ``slider K UUID LO HI`` (the
  handle of the session's slider to drag and its range);
* each client sends ``GuiUpdateMessage``s for that slider at ``RATE`` per second, the value
  swept back and forth, as ``bench_explorer.scripted_clients`` does in one process;
* with ``CHURN`` > 0 the oldest client leaves every ``CHURN`` seconds and a new one joins;
* after ``SECONDS`` every client leaves and the process prints ``done MOVES`` and exits.

    python tests/app/helpers/client_process.py PORT CLIENTS SECONDS RATE CHURN
"""

from __future__ import annotations

import asyncio
import math
import sys

import msgspec
from viser._messages import GuiUpdateMessage

from scripted import open_socket  # this folder: the script's own, first on sys.path


async def _reader() -> asyncio.StreamReader:
    loop = asyncio.get_running_loop()
    reader = asyncio.StreamReader()
    await loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(reader), sys.stdin)
    return reader


async def run(port: int, clients: int, seconds: float, rate: float, churn: float) -> int:
    stdin = await _reader()
    loop = asyncio.get_running_loop()
    moves = 0
    joined = 0
    live: list[tuple[object, asyncio.Task, asyncio.Task]] = []

    async def join() -> None:
        nonlocal joined
        k = joined
        joined += 1
        ws, drainer = await open_socket(port)
        print(f"joined {k}", flush=True)
        line = (await stdin.readline()).decode().split()
        if len(line) != 5 or line[0] != "slider" or int(line[1]) != k:
            raise RuntimeError(f"expected 'slider {k} UUID LO HI', got {line}")
        uuid, lo, hi = line[2], float(line[3]), float(line[4])

        async def drag() -> None:
            nonlocal moves
            j = 0
            while True:
                value = lo + (hi - lo) * (0.5 + 0.4 * math.sin(0.2 * j + k))
                await ws.send(msgspec.msgpack.encode(GuiUpdateMessage(uuid, {"value": value}).as_serializable_dict()))
                j += 1
                moves += 1
                await asyncio.sleep(1.0 / rate)

        live.append((ws, drainer, asyncio.create_task(drag())))

    async def leave(entry) -> None:
        ws, drainer, dragger = entry
        dragger.cancel()
        drainer.cancel()
        await ws.close()

    for _ in range(clients):
        await join()
    print("started", flush=True)
    end = loop.time() + seconds
    next_churn = loop.time() + churn if churn > 0 else math.inf
    while loop.time() < end:
        if loop.time() >= next_churn:
            await leave(live.pop(0))
            await join()
            next_churn += churn
        await asyncio.sleep(0.05)
    while live:
        await leave(live.pop())
    print(f"done {moves}", flush=True)
    return 0


if __name__ == "__main__":
    port, clients, seconds, rate, churn = sys.argv[1:6]
    sys.exit(asyncio.run(run(int(port), int(clients), float(seconds), float(rate), float(churn))))
