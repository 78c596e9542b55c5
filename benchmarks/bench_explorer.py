"""Server-side timings of the explorer: slicing, opening a large map, the readout rate.

    python benchmarks/bench_explorer.py                   # 186k- and 372k-box maps, readout rate on data/spatial6.h5
    python benchmarks/bench_explorer.py --large 10000000  # also a 10M-box map: open, slice (writes a temporary file)
    python benchmarks/bench_explorer.py --clients 5       # only: 5 headless Chromium pages dragging sliders at once
    python benchmarks/bench_explorer.py --clients 20 --scripted            # 20 websocket clients, no rendering
    python benchmarks/bench_explorer.py --clients 20 --scripted --client-process   # the clients in a process of their own
    python benchmarks/bench_explorer.py --clients 20 --scripted --seconds 600 --churn 15   # clients leave and join; RSS
    python benchmarks/bench_explorer.py --clients 5 --scripted --map data/spatial6-full.h5   # on the whole robot's map
    python benchmarks/bench_explorer.py --first-readout   # only: page open to first readout, headless Chromium

``--clients N``: the explorer on data/spatial6.h5 and N pages of Debian's chromium, each
dragging its panda_joint4 slider with the mouse (button held, moved back and forth) for
``--seconds``; the server-side latency of each answered update is the time from the
slider message's arrival on the server's websocket (``app.latency``) to the readout it
caused being queued for sending (``Session.timings["latency"]``), over all clients.

Maps are synthetic (``smap_core.maps.smap.synthetic_map``: a curved 4-D sheet in 5-D, dyadic
boxes, Morton order), tiled along the first coordinate to reach the requested size.  A
slice is timed from the slider value to the arrays handed to viser (query, projection,
merge, colours, batched-mesh or point-cloud update on a server with no client): the work
on the server between a slider move and the message leaving.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import os
import subprocess
import sys
import tempfile
import threading
import time
import weakref
from pathlib import Path
from typing import Any

import numpy as np
import viser

import smap_core
from app.logic.configuration import joint_bounds, start_configuration
from app.logic.maps import DATA_DIR, MapEntry, default_map_path, prepare
from app.logic.readout import readout
from app.logic.slicing import ViewFrame, slice_coords
from app.scene.map_view import MapView
from app.server import Explorer
from smap_core.maps.smap import SMap, load_map, synthetic_map

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "app"))  # the browser helpers of the tests
from helpers.browser import chromium_path, open_pages, wait_for  # noqa: E402
from helpers.scripted import ScriptedClient, rss_bytes  # noqa: E402

CLIENT_PROCESS = Path(__file__).resolve().parents[1] / "tests" / "app" / "helpers" / "client_process.py"


def tiled_map(boxes: int, seed: int = 1):
    """A synthetic 5-D map of at least ``boxes`` boxes: copies of one sheet side by side along q_1."""
    base = synthetic_map(5, epsilon=0.09, initial_splits=5, seed=seed)
    k = max(1, int(np.ceil(boxes / len(base))))
    shift = np.zeros((k, 1, 5))
    shift[:, 0, 0] = np.arange(k)
    lower = (base.lower[None] + shift).reshape(-1, 5)
    upper = (base.upper[None] + shift).reshape(-1, 5)
    status = np.tile(np.where(np.arange(len(base)) % 7 == 0, 0, 2).astype(np.uint8), k)
    hi = np.ones(5)
    hi[0] = float(k)
    return SMap(lower, upper, status, joints=[f"joint{i + 1}" for i in range(5)], search_lower=np.zeros(5),
                search_upper=hi, robot="synthetic", criterion="synthetic", epsilon=0.09, initial_splits=5)


def time_slices(entry, target, *, slices: int = 40, seed: int = 0) -> dict[str, float]:
    """Median and max time of ``slices`` random slices drawn into ``target``'s scene (ms), and sizes."""
    smap = entry.smap
    view = MapView(target)
    axes = (0, 1, 2) if smap.search_upper[0] - smap.search_lower[0] <= 1.0 else (1, 2, 3)
    view.set_frame(ViewFrame.of(smap.search_lower, smap.search_upper, axes), ("a", "b", "c"))
    coords = slice_coords(smap.searched, axes)
    rng = np.random.default_rng(seed)
    times, drawn, met = [], [], []
    for _ in range(slices):
        values = smap.search_lower[coords] + rng.random(len(coords)) * (smap.search_upper - smap.search_lower)[coords]
        t0 = time.perf_counter()
        geo = view.show_slice(entry.index, smap.status, coords, values, 0.03)
        times.append(time.perf_counter() - t0)
        drawn.append(len(geo))
        met.append(geo.total)
    t = np.array(times) * 1e3
    return {"median_ms": float(np.median(t)), "max_ms": float(t.max()), "boxes_met_median": float(np.median(met)),
            "drawn_median": float(np.median(drawn)), "drawn_max": float(np.max(drawn))}


def readout_rate(path: str, seconds: float = 3.0) -> dict[str, float]:
    """Readouts (distance exact and sphere, nearest box, det J*, manipulability) per second along a drag."""
    smap = load_map(path)
    robot = smap_core.load_robot(smap.robot)
    q = start_configuration(robot, smap)
    readout(smap, robot, q)  # compile and build the index outside the timing
    k, t0 = 0, time.perf_counter()
    times = []
    while time.perf_counter() - t0 < seconds:
        qk = q.copy()
        qk[k % robot.n] += 0.002 * np.sin(0.1 * k)
        times.append(readout(smap, robot, qk).seconds)
        k += 1
    return {"readouts_per_s": k / (time.perf_counter() - t0), "median_ms": float(np.median(times) * 1e3)}


def multi_client(clients: int = 5, seconds: float = 20.0, *, width: int = 800, height: int = 500) -> dict[str, float]:
    """Latency percentiles (ms) with ``clients`` browsers dragging a slider at once (see the module docstring)."""
    from playwright.sync_api import sync_playwright  # only this mode drives Chromium

    entry, robot = prepare(str(DATA_DIR / "spatial6.h5"), None)
    ex = Explorer(entry, robot, host="127.0.0.1", port=0)
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium_path(), headless=True)
            pages = open_pages(browser, ex, clients, width=width, height=height)
            tracks = []
            for page, s in pages:
                s.timings["latency"].clear()
                box = page.locator(".mantine-Slider-root").nth(2).bounding_box()
                x0, y, w = box["x"], box["y"] + box["height"] / 2, box["width"]
                thumb = page.get_by_role("slider").nth(2).bounding_box()
                page.mouse.move(thumb["x"] + thumb["width"] / 2, thumb["y"] + thumb["height"] / 2)
                page.mouse.down()
                tracks.append((x0, y, w))
            t0, k, moves = time.perf_counter(), 0, 0
            while time.perf_counter() - t0 < seconds:
                for i, ((page, _), (x0, y, w)) in enumerate(zip(pages, tracks)):
                    page.mouse.move(x0 + w * (0.5 + 0.4 * np.sin(0.15 * k + i)), y)
                    moves += 1
                k += 1
            for page, _ in pages:
                page.mouse.up()
            for _, s in pages:
                s.worker.idle(10)
            lat = np.concatenate([np.array(s.timings["latency"]) for _, s in pages]) * 1e3
            per_client = [len(s.timings["latency"]) for _, s in pages]
            browser.close()
    finally:
        ex.stop()
    if len(lat) == 0:
        raise RuntimeError("no slider update reached the server")
    return {"updates": float(len(lat)), "moves": float(moves), "seconds": seconds,
            "min_per_client": float(min(per_client)), "p50_ms": float(np.percentile(lat, 50)),
            "p95_ms": float(np.percentile(lat, 95)), "max_ms": float(lat.max())}


def first_readout(map_path: str | None, robot_name: str | None = None, pages: int = 3) -> dict[str, float]:
    """Seconds from ``page.goto`` to the certified interval shown in the page (headless Chromium),
    with the server-side parts: session created (the client connected), first readout sent."""
    from playwright.sync_api import sync_playwright  # only this mode drives Chromium

    t0 = time.perf_counter()
    entry, robot = prepare(map_path, robot_name)
    t_prepare = time.perf_counter() - t0
    ex = Explorer(entry, robot, host="127.0.0.1", port=0)
    shown, created, sent = [], [], []
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium_path(), headless=True)
            for _ in range(pages):
                before = set(ex.sessions)
                page = browser.new_page(viewport={"width": 1280, "height": 760})
                t0 = time.perf_counter()
                page.goto(ex.url, wait_until="commit")
                page.get_by_text("certified interval").first.wait_for(timeout=180_000)
                shown.append(time.perf_counter() - t0)
                s = ex.sessions[sorted(set(ex.sessions) - before)[0]]
                created.append(s.created - t0)
                sent.append(wait_for(lambda: s.first_readout_at, 30) - t0)
                page.close()
            browser.close()
    finally:
        ex.stop()
    return {"prepare_s": t_prepare, "shown_s": float(np.median(shown)), "shown_max_s": float(np.max(shown)),
            "connected_s": float(np.median(created)), "sent_s": float(np.median(sent))}


def scripted_clients(clients: int = 5, seconds: float = 20.0, rate_hz: float = 20.0, *, churn: float = 0.0,
                     sample_s: float = 10.0, map_path: str | None = None, process: bool = False) -> dict[str, Any]:
    """Like ``multi_client`` with websocket clients speaking viser's protocol (no rendering:
    ``tests/app/helpers/scripted.py``); ``map_path`` "none": spatial6 without a map.

    Each client sends ``GuiUpdateMessage``s for its own panda_joint4 slider at ``rate_hz``
    (a browser slider sends at most about 20 per second), the value swept back and forth.
    ``churn`` > 0: every ``churn`` seconds the oldest client leaves and a new one joins, so
    that over the run many sessions are built and released. The server's resident memory
    (this process's RSS: the server and its scripted clients) is sampled every ``sample_s``
    seconds, and once more after every client has left. Each readout includes the live
    certificate (``app.logic.certified.LIVE_BUDGET``); the proofs' own times are reported beside.
    ``process``: the clients run in a process of their own (``helpers/client_process.py``), as
    real clients do, so the server's process (whose RSS is then the server's alone) does
    only the server's work; else they share this process and its interpreter lock.
    """
    if map_path == "none":  # no map: the robot alone, every readout certified on demand
        entry, robot = prepare(None, "spatial6")
    else:
        entry, robot = prepare(map_path or str(DATA_DIR / "spatial6.h5"), None)
    entry.wait_ready()  # the dragging, not the start: a large map's distance index is built first
    ex = Explorer(entry, robot, host="127.0.0.1", port=0)
    latencies: list = []
    """Each session's latency deque (not the session: a departed one must be free to go)."""
    proofs: list = []
    """Each session's list of live proof times (seconds)."""
    certs: list = []
    """Each session's certificate latencies (arrival to the certificate at that configuration shown)."""
    built = 0
    refs: list = []
    """Weak references to the sessions: how many the server still holds after every client left."""
    samples: list[tuple[float, int, int]] = []
    """(seconds since the start, RSS bytes, sessions alive)."""
    moves = 0
    origin = [0.0]
    """time.perf_counter() when the clients had joined (the samples count from there)."""

    async def drag(c: ScriptedClient, i: int, until: float) -> None:
        nonlocal moves
        loop = asyncio.get_running_loop()
        s = c.session
        lo, hi = joint_bounds(robot, s.entry.smap)
        k = 0
        while loop.time() < until:
            await c.set_value(s.joint_sliders[2], float(lo[2] + (hi[2] - lo[2]) * (0.5 + 0.4 * np.sin(0.2 * k + i))))
            k += 1
            moves += 1
            await asyncio.sleep(1.0 / rate_hz)

    async def run() -> None:
        loop = asyncio.get_running_loop()
        live: list[tuple[ScriptedClient, asyncio.Task]] = []
        joined = 0

        async def join(until: float) -> None:
            nonlocal joined, built
            c = await ScriptedClient.connect(ex)  # one after the other, so each knows its session
            await c.ready()
            latencies.append(c.session.timings["latency"])
            proofs.append(c.session.readout.seconds)
            certs.append(c.session.readout.latency)
            refs.append(weakref.ref(c.session))
            built += 1
            live.append((c, asyncio.create_task(drag(c, joined, until))))
            joined += 1

        for _ in range(clients):
            await join(loop.time() + seconds + 3600)  # the drags stop with the run below
        t0 = loop.time()
        origin[0] = time.perf_counter()
        end = t0 + seconds
        next_sample, next_churn = t0, (t0 + churn if churn > 0 else float("inf"))
        while loop.time() < end:
            now = loop.time()
            if now >= next_sample:
                compact()
                samples.append((now - t0, rss_bytes(), len(ex.sessions)))
                next_sample += sample_s
            if now >= next_churn:
                c, task = live.pop(0)
                task.cancel()
                await c.close()
                await join(end)
                next_churn += churn
            await asyncio.sleep(0.05)
        while live:
            c, task = live.pop()
            task.cancel()
            await c.close()

    def compact() -> None:
        """The timings of departed sessions as float arrays (8 bytes per value, not a deque's
        float objects): what this benchmark keeps must not be what its RSS samples measure."""
        for i in range(len(refs)):
            if refs[i]() is None:
                for record in (latencies, proofs, certs):
                    if i < len(record) and not isinstance(record[i], np.ndarray):
                        record[i] = np.array(record[i], dtype=np.float64)

    def run_process() -> None:
        """The clients in a process of their own (``tests/app/helpers/client_process.py``)."""
        nonlocal moves, built
        child = subprocess.Popen([sys.executable, str(CLIENT_PROCESS), str(ex.port), str(clients), str(seconds),
                                  str(rate_hz), str(churn)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        seen = set(ex.sessions)
        stop = threading.Event()

        def sample() -> None:
            while not stop.wait(sample_s):
                compact()
                samples.append((time.perf_counter() - origin[0], rss_bytes(), len(ex.sessions)))

        sampler = threading.Thread(target=sample, daemon=True)
        try:
            for line in child.stdout:
                words = line.split()
                if words[:1] == ["joined"]:
                    new = wait_for(lambda: sorted(set(ex.sessions) - seen), 60, what="the new client's session")
                    seen.add(new[0])
                    s = ex.sessions[new[0]]
                    wait_for(lambda: s.last_readout is not None, 60, what="the first readout")
                    latencies.append(s.timings["latency"])
                    proofs.append(s.readout.seconds)
                    certs.append(s.readout.latency)
                    refs.append(weakref.ref(s))
                    built += 1
                    lo, hi = joint_bounds(robot, s.entry.smap)
                    child.stdin.write(f"slider {words[1]} {s.joint_sliders[2]._impl.uuid} {float(lo[2])!r} {float(hi[2])!r}\n")
                    child.stdin.flush()
                    del s
                elif words[:1] == ["started"]:
                    origin[0] = time.perf_counter()
                    samples.append((0.0, rss_bytes(), len(ex.sessions)))
                    sampler.start()
                elif words[:1] == ["done"]:
                    moves = int(words[1])
                    break
        finally:
            stop.set()
            if child.wait(60) != 0:
                raise RuntimeError(f"the client process failed (exit status {child.returncode})")

    try:
        run_process() if process else asyncio.run(run())
        wait_for(lambda: not ex.sessions, 60, what="every session to be released")

        def freed() -> bool:  # a departed session's worker may still finish its last job
            gc.collect()
            return all(r() is None for r in refs)

        try:
            wait_for(freed, 20, step=0.5, what="the departed sessions to be freed")
        except TimeoutError:
            pass  # reported below: how many remain
        samples.append((time.perf_counter() - origin[0], rss_bytes(), len(ex.sessions)))
        lat = np.concatenate([np.array(d) for d in latencies]) * 1e3
        per_client = [len(d) for d in latencies[:clients]]
        proof = np.concatenate([np.array(d, dtype=float) for d in proofs]) * 1e3 if proofs else np.zeros(0)
        proof = proof[proof > 0]  # 0: a carried certificate, no proof
        cert = np.concatenate([np.array(d, dtype=float) for d in certs]) * 1e3 if certs else np.zeros(0)
    finally:
        ex.stop()
    if len(lat) == 0:
        raise RuntimeError("no slider update reached the server")
    return {"updates": float(len(lat)), "moves": float(moves), "seconds": seconds,
            "min_per_client": float(min(per_client)), "p50_ms": float(np.percentile(lat, 50)),
            "p95_ms": float(np.percentile(lat, 95)), "max_ms": float(lat.max()), "sessions": built,
            "sessions_alive": sum(r() is not None for r in refs),
            "proof_p50_ms": float(np.percentile(proof, 50)) if len(proof) else float("nan"),
            "proof_p95_ms": float(np.percentile(proof, 95)) if len(proof) else float("nan"),
            "proofs": float(len(proof)), "certificates": float(len(cert)),
            "cert_p50_ms": float(np.percentile(cert, 50)) if len(cert) else float("nan"),
            "cert_p95_ms": float(np.percentile(cert, 95)) if len(cert) else float("nan"),
            "rss": samples}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python benchmarks/bench_explorer.py", description=__doc__.splitlines()[0])
    p.add_argument("--large", type=int, default=0, help="also time a map of this many boxes (e.g. 10000000)")
    p.add_argument("--clients", type=int, default=0, help="only: this many browsers dragging sliders at once")
    p.add_argument("--seconds", type=float, default=20.0, help="how long the clients drag (default %(default)s)")
    p.add_argument("--scripted", action="store_true",
                   help="with --clients: websocket clients speaking viser's protocol instead of Chromium pages")
    p.add_argument("--churn", type=float, default=0.0,
                   help="with --scripted: every this many seconds one client leaves and a new one joins")
    p.add_argument("--client-process", action="store_true",
                   help="with --scripted: the clients in a process of their own (as real clients), not the server's")
    p.add_argument("--sample", type=float, default=10.0, help="with --scripted: seconds between RSS samples")
    p.add_argument("--map", default=None, help="with --scripted or --first-readout: the map (default data/spatial6.h5; "
                                                "for --first-readout the explorer's default; 'none': no map)")
    p.add_argument("--first-readout", action="store_true", help="only: page open to first readout (3 pages)")
    args = p.parse_args(argv)
    if args.first_readout:
        load = os.getloadavg()
        none = args.map == "none"
        path = None if none else (args.map or str(default_map_path()))
        r = first_readout(path, "spatial6" if none else None)
        print(f"first readout ({'no map' if none else Path(path).name}): shown in the page {r['shown_s']:.1f} s after "
              f"page open (median of 3, max {r['shown_max_s']:.1f} s); client connected at {r['connected_s']:.1f} s, "
              f"readout sent at {r['sent_s']:.1f} s; map and robot loaded before the server in {r['prepare_s']:.1f} s; "
              f"load average before {load[0]:.1f}, after {os.getloadavg()[0]:.1f}", flush=True)
        return 0
    if args.clients:
        load = os.getloadavg()
        if args.scripted:
            r = scripted_clients(args.clients, args.seconds, churn=args.churn, sample_s=args.sample, map_path=args.map,
                                 process=args.client_process)
        else:
            r = multi_client(args.clients, args.seconds)
        kind = ("scripted websocket" + (" (in a process of their own)" if args.client_process else "")) if args.scripted \
            else "Chromium"
        print(f"{kind} clients {args.clients}: {r['updates']:.0f} readout updates in {r['seconds']:.0f} s "
              f"(at least {r['min_per_client']:.0f} per client, {r['moves']:.0f} slider moves sent); server-side latency "
              f"median {r['p50_ms']:.1f} ms, p95 {r['p95_ms']:.1f} ms, max {r['max_ms']:.1f} ms"
              + (f"; the live proofs' own time median {r['proof_p50_ms']:.1f} ms, p95 {r['proof_p95_ms']:.1f} ms "
                 f"({r['proofs']:.0f} proofs); arrival to the certificate at that configuration shown (carried or "
                 f"proven; {r['certificates']:.0f} shown) median {r['cert_p50_ms']:.1f} ms, p95 {r['cert_p95_ms']:.1f} ms"
                 if "proofs" in r else "") + "; "
              f"load average before {load[0]:.1f}, after {os.getloadavg()[0]:.1f}", flush=True)
        if "rss" in r:
            print(f"sessions built {r['sessions']} (still in memory after all left: {r['sessions_alive']}); RSS (MiB) at seconds: "
                  + ", ".join(f"{t:.0f} s {b / 2**20:.0f} ({n} clients)" for t, b, n in r["rss"]), flush=True)
        return 0
    server = viser.ViserServer(port=0, verbose=False)
    try:
        for boxes in (186_000, 372_000):
            smap = tiled_map(boxes)
            entry = MapEntry.from_smap(smap, "synthetic", background=False)
            r = time_slices(entry, server)
            print(f"slice  {len(smap):>10,} boxes: median {r['median_ms']:.1f} ms, max {r['max_ms']:.1f} ms "
                  f"({r['boxes_met_median']:.0f} boxes meet a slice, {r['drawn_median']:.0f} drawn; "
                  f"slice index {entry.open_seconds * 1e3:.0f} ms)", flush=True)
        spatial = DATA_DIR / "spatial6.h5"
        if spatial.is_file():
            r = readout_rate(str(spatial))
            print(f"readout data/spatial6.h5: {r['readouts_per_s']:.0f} per second (median {r['median_ms']:.2f} ms)",
                  flush=True)
        if args.large:
            t0 = time.perf_counter()
            smap = tiled_map(args.large)
            fd, path = tempfile.mkstemp(suffix=".h5")
            os.close(fd)
            try:
                smap.save(path)
                made = time.perf_counter() - t0
                size = os.path.getsize(path)
                del smap
                t0 = time.perf_counter()
                big = load_map(path)
                t_read = time.perf_counter() - t0
                entry = MapEntry.from_smap(big, "large", background=True, t0=t0)
                t_open = time.perf_counter() - t0
                r = time_slices(entry, server, slices=20)
                print(f"large  {len(big):>10,} boxes ({size / 1e6:.0f} MB file, made in {made:.0f} s): "
                      f"open {t_open:.1f} s (read {t_read:.1f} s + slice index {t_open - t_read:.2f} s); "
                      f"slice median {r['median_ms']:.0f} ms, max {r['max_ms']:.0f} ms "
                      f"({r['boxes_met_median']:.0f} boxes meet a slice, {r['drawn_median']:.0f} drawn)", flush=True)
                entry.wait_ready()
                print(f"large  distance index built in the background in {entry.index_seconds:.1f} s", flush=True)
                r = time_slices(entry, server, slices=20, seed=1)
                print(f"large  slice after indexing: median {r['median_ms']:.0f} ms, max {r['max_ms']:.0f} ms "
                      f"({r['boxes_met_median']:.0f} boxes meet a slice, {r['drawn_median']:.0f} drawn)", flush=True)
                q = big.search_lower + 0.37 * (big.search_upper - big.search_lower)
                big.distance(q)
                t0 = time.perf_counter()
                for k in range(200):
                    big.distance(q + 0.001 * k, "exact")
                    big.distance(q + 0.001 * k, "sphere")
                print(f"large  distance exact + sphere: {(time.perf_counter() - t0) / 200 * 1e3:.2f} ms per readout",
                      flush=True)
            finally:
                os.unlink(path)
    finally:
        server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
