"""The whole ``smap compute`` command's wall time, start-up included, against an earlier commit.

Run:  python benchmarks/bench_command.py --baseline 14e7a74 [--scenarios planar3,spatial6] [--workers 2] [--repeat 5]

What a user waits for: ``python -m smap_core.cli compute SCENARIO --workers W --out TMP`` in
a fresh interpreter, from the interpreter's start to its exit (imports, the kernels' load,
the pool's start, the search, the map's file and the checkpoint's removal). The baseline
commit is extracted as in ``bench_engine.py`` (``~/.cache/smap-bench/<commit>``) and run with
``PYTHONPATH`` pointing at it, this tree likewise. Each tree runs each scenario once untimed
first (its compiled kernels cached, as on any later run); then the two alternate,
``--repeat`` rounds, so that both share the machine's load. Prints the best and the median
wall time per tree, the CPU time of the best run (the process and its pool workers), their
ratios baseline / current, and whether the two maps hold the same boxes.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_engine import ROOT, _uptime, baseline_tree, round_order  # noqa: E402


def run_command(tree: Path, scenario: str, workers: int, out: Path) -> tuple[float, float]:
    """(wall seconds, CPU seconds) of one whole ``smap compute`` on the code in ``tree``."""
    out.unlink(missing_ok=True)
    env = dict(os.environ, PYTHONPATH=str(tree))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "smap_core.cli", "compute", scenario, "--workers", str(workers), "--out", str(out), "--quiet"],
                          env=env, cwd=str(tree), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{tree}: smap compute {scenario} failed: {proc.stderr.strip().splitlines()[-1:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def boxes_digest(path: Path) -> str:
    """SHA-256 of the map's boxes (bounds and statuses, sorted): equal maps, equal digests."""
    import numpy as np

    from smap_core.maps.smap import load_map

    smap = load_map(path)
    order = np.lexsort(np.concatenate([smap.lower, smap.upper], axis=1).T[::-1])
    h = hashlib.sha256()
    for a in (smap.lower[order], smap.upper[order], smap.status[order]):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="a git commit whose command is timed beside this tree's")
    parser.add_argument("--scenarios", default="planar3,spatial6")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    trees = {"baseline": baseline_tree(args.baseline), "current": ROOT}
    print(f"machine: {os.cpu_count()} cores; workers {args.workers}; {args.repeat} alternating round(s); baseline {args.baseline}")
    print(f"load before: {_uptime()}\n")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in args.scenarios.split(","):
            outs = {who: Path(tmp) / f"{who}-{scenario}.h5" for who in trees}
            for who, tree in trees.items():  # untimed: the kernels cached, as on any later run
                run_command(tree, scenario, args.workers, outs[who])
            runs: dict[str, list[tuple[float, float]]] = {who: [] for who in trees}
            for rnd in range(args.repeat):
                for who in round_order(rnd):
                    runs[who].append(run_command(trees[who], scenario, args.workers, outs[who]))
                    print(f"  {scenario} {who} round {rnd + 1}: {runs[who][-1][0]:.2f} s wall, {runs[who][-1][1]:.2f} s CPU", flush=True)
            same = boxes_digest(outs["baseline"]) == boxes_digest(outs["current"])
            rows.append((scenario, runs, same))
    print(f"\nload after: {_uptime()}\n")
    print(f"| scenario | best wall s {args.baseline} | best wall s current | ratio | median wall s {args.baseline} | median wall s current | ratio "
          f"| CPU s {args.baseline} | CPU s current | the same boxes |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |")
    for scenario, runs, same in rows:
        best = {who: min(r) for who, r in runs.items()}
        med = {who: statistics.median(w for w, _ in r) for who, r in runs.items()}
        b, c = best["baseline"], best["current"]
        print(f"| {scenario} | {b[0]:.2f} | {c[0]:.2f} | {b[0] / c[0]:.2f}x | {med['baseline']:.2f} | {med['current']:.2f} | "
              f"{med['baseline'] / med['current']:.2f}x | {b[1]:.2f} | {c[1]:.2f} | {'yes' if same else 'NO'} |")


if __name__ == "__main__":
    main()
