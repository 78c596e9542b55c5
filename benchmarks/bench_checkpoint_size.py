"""Bytes per stored box of a checkpoint, mid-run and after a whole run, against the map.

    PYTHONPATH=$PWD python benchmarks/bench_checkpoint_size.py [--scenario spatial6-full] [--seconds 90]
    PYTHONPATH=$PWD python benchmarks/bench_checkpoint_size.py --whole [--scenario spatial6]

Mid-run (default): ``smap compute SCENARIO --workers 1 --checkpoint-every 10`` is killed
(``kill -9`` of its process group) after ``--seconds``; the checkpoint's files are summed and
divided by the boxes stored in its part and units segments (the open frontier's leaves
included). ``--whole``: ``compute_map(MapRequest.from_scenario(SCENARIO), backend="process", checkpoint=..., checkpoint_every=5)``
to the end, the checkpoint's parts against the saved map.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def mid_run(scenario: str, seconds: float) -> str:
    import h5py

    d = Path(tempfile.mkdtemp(prefix="smap-cksize-"))
    code = "import sys; from smap_core.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen([sys.executable, "-c", code, "compute", scenario, "--workers", "1", "--checkpoint-every", "10",
                             "-q", "-o", str(d / "m.h5")], cwd=d, start_new_session=True)
    time.sleep(seconds)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    sizes = {"part": 0, "units": 0, "problem": 0}
    stored = 0
    for f in (d / "m.h5.ckpt").iterdir():
        kind = f.name.split("-")[0].split(".")[0]
        if kind not in sizes:
            continue
        sizes[kind] += f.stat().st_size
        if kind != "problem":
            with h5py.File(f, "r") as h:
                stored += len(h["status"])
    total = sum(sizes.values())
    return (f"{scenario}, killed after {seconds:g} s (--workers 1): {stored} boxes stored; checkpoint {total} B = "
            f"{total / max(stored, 1):.1f} B per stored box (parts {sizes['part']} B, unit segments {sizes['units']} B)")


def whole(scenario: str) -> str:
    from smap_core.engine.compute import compute_map
    from smap_core.engine.request import MapRequest

    d = Path(tempfile.mkdtemp(prefix="smap-cksize-"))
    ck = d / "m.h5.ckpt"
    smap = compute_map(MapRequest.from_scenario(scenario), backend="process", checkpoint=ck, checkpoint_every=5.0)
    smap.save(d / "m.h5")
    parts = sum(p.stat().st_size for p in ck.glob("part-*.h5"))
    size = (d / "m.h5").stat().st_size
    return (f"{scenario}, whole run: {len(smap)} boxes; checkpoint parts {parts} B = {parts / len(smap):.2f} B per box; "
            f"map {size} B = {size / len(smap):.2f} B per box")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=None)
    parser.add_argument("--seconds", type=float, default=90.0)
    parser.add_argument("--whole", action="store_true")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    line = whole(args.scenario or "spatial6") if args.whole else mid_run(args.scenario or "spatial6-full", args.seconds)
    print(f"{line} (load {load:.1f} at the start)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
