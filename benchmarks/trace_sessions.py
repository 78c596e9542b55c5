"""What a session leaves behind in the explorer's server: Python allocations (``tracemalloc``)
and the process's RSS, between the 10th and the last of many sessions built one after another.

    python benchmarks/trace_sessions.py [--sessions 50] [--map data/spatial6.h5]

Each session is a scripted websocket client (``tests/app/helpers/scripted.py``) that waits
for its first readout, drags its panda_joint4 slider through 20 moves and leaves; the next
one joins once the server has released it. Prints the RSS every 10 sessions, then the
allocation sites that grew most (by traceback) between the 10th session and the end.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import sys
import tracemalloc
from pathlib import Path

import numpy as np

from app.logic.maps import prepare
from app.server import Explorer

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "app"))  # the tests' scripted clients
from helpers.scripted import ScriptedClient, rss_bytes  # noqa: E402


def trim_heap() -> float | None:
    """glibc's ``malloc_trim(0)``, then the RSS [MiB]; None where there is no glibc."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.malloc_trim(0)
    except (OSError, AttributeError):
        return None
    return rss_bytes() / 2**20


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sessions", type=int, default=50)
    p.add_argument("--map", default=str(Path(__file__).resolve().parents[1] / "data" / "spatial6.h5"))
    p.add_argument("--top", type=int, default=6, help="allocation sites to print")
    args = p.parse_args(argv)
    entry, robot = prepare(args.map, None)
    entry.wait_ready()
    ex = Explorer(entry, robot, host="127.0.0.1", port=0)
    snaps: dict[str, tracemalloc.Snapshot] = {}
    rss: dict[str, float] = {}

    async def one(k: int) -> None:
        c = await ScriptedClient.connect(ex)
        await c.ready()
        slider = c.session.joint_sliders[2]
        lo, hi = slider.min, slider.max
        for j in range(20):
            await c.set_value(slider, float(lo + (hi - lo) * (0.5 + 0.4 * np.sin(0.2 * j + k))))
            await asyncio.sleep(0.03)
        await c.close()

    async def run() -> None:
        for k in range(args.sessions):
            await one(k)
            while ex.sessions:
                await asyncio.sleep(0.05)
            if k == 10:
                gc.collect()
                tracemalloc.start(25)
                snaps["start"], rss["start"] = tracemalloc.take_snapshot(), rss_bytes() / 2**20
            if k % 10 == 0:
                print(f"session {k}: RSS {rss_bytes() / 2**20:.1f} MiB", flush=True)
        await asyncio.sleep(3.0)  # a departed session's last proof may still finish
        gc.collect()
        snaps["end"], rss["end"] = tracemalloc.take_snapshot(), rss_bytes() / 2**20

    try:
        asyncio.run(run())
    finally:
        ex.stop()
    trimmed = trim_heap()
    if trimmed is not None:
        print(f"after malloc_trim(0) (the C heap's free memory given back to the system): RSS {trimmed:.1f} MiB")
    diff = snaps["end"].compare_to(snaps["start"], "traceback")
    grown = sum(max(d.size_diff, 0) for d in diff) / 2**20
    print(f"sessions 10 to {args.sessions}: RSS {rss['start']:.1f} -> {rss['end']:.1f} MiB; "
          f"Python allocations grew {grown:.2f} MiB (tracemalloc)")
    for d in diff[:args.top]:
        frames = list(d.traceback)  # oldest first: the last is where the block was allocated
        ours = next((f for f in reversed(frames) if "/app/" in f.filename or "/smap_core/" in f.filename), None)
        where = f"{frames[-1].filename}:{frames[-1].lineno}" + (f" (from {ours.filename}:{ours.lineno})" if ours else "")
        print(f"  {d.size_diff / 1024:+.1f} KiB in {d.count_diff:+d} blocks at {where}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
