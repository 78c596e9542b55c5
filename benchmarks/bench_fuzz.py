"""Fuzz every file smap reads: random damage, read under a watchdog, outcomes counted.

    PYTHONPATH=$PWD python benchmarks/bench_fuzz.py [--count 10000] [--seed 0] [--timeout 5]

Mutations (zeroed runs, flipped bits, truncation, appended bytes, swapped blocks) of a
shipped map and a small map with every optional part (read whole, and by region), the
segments of a small run's checkpoint (problem, part, units), the shipped robot specs and
scenarios; each read in a worker subprocess with a per-read timeout (tests/fuzz/fuzzing.py).
Prints the counts per file kind and outcome (refused / identical / hang / traceback /
wrong-but-accepted) and every finding; exit status 1 if a binary file was hung on, raised
a traceback or was read to a wrong result.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "fuzz"))

import fuzzing  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=10_000, help="mutations (default 10000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=5.0, help="watchdog seconds per read (default 5)")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    t0 = time.perf_counter()

    def progress(done, counts):
        bad = sum(v for (k, o), v in counts.items() if o in ("hang", "traceback"))
        print(f"  {done} mutations, {time.perf_counter() - t0:.0f} s, {bad} hangs or tracebacks", flush=True)

    report = fuzzing.run(args.count, args.seed, timeout=args.timeout, progress=progress)
    print(f"{args.count} mutations, seed {args.seed}, watchdog {args.timeout:g} s, {report.seconds:.0f} s "
          f"(load {load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end)")
    print(report.table())
    text = sum(v for (k, o), v in report.counts.items() if k in fuzzing.TEXT_KINDS and o == "wrong-but-accepted")
    if text:
        print(f"({text} text files read to another valid robot or scenario: hand-written TOML has no checksum)")
    for f in report.findings:
        print("finding:", *f)
    return 1 if report.findings else 0


if __name__ == "__main__":
    sys.exit(main())
