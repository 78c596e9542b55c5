"""Server-side timings of the explorer: slicing, opening a large map, the readout rate.

    python -m app.bench                 # 186k- and 372k-box maps, readout rate on data/spatial6.h5
    python -m app.bench --large 10000000  # also a 10M-box map: open, slice (writes a temporary file)

Maps are synthetic (``smap_core.maps.smap.synthetic_map``: a curved 4-D sheet in 5-D, dyadic
boxes, Morton order), tiled along the first coordinate to reach the requested size.  A
slice is timed from the slider value to the arrays handed to viser (query, projection,
merge, colours, batched-mesh or point-cloud update on a server with no client): the work
on the server between a slider move and the message leaving.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np


def tiled_map(boxes: int, seed: int = 1):
    """A synthetic 5-D map of at least ``boxes`` boxes: copies of one sheet side by side along q_1."""
    from smap_core.maps.smap import SMap, synthetic_map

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
    from app.map_view import MapView
    from app.slicing import ViewFrame, slice_coords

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
    import smap_core
    from smap_core.maps.smap import load_map

    from app.state import readout, start_configuration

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


def main(argv: list[str] | None = None) -> int:
    import viser

    from app.maps import DATA_DIR, MapEntry
    from smap_core.maps.smap import load_map

    p = argparse.ArgumentParser(prog="python -m app.bench", description=__doc__.splitlines()[0])
    p.add_argument("--large", type=int, default=0, help="also time a map of this many boxes (e.g. 10000000)")
    args = p.parse_args(argv)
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
