"""The rank criteria of a redundant arm on the same boxes: certified fraction and CPU per box.

Run:  python benchmarks/bench_rank.py [--scenario spatial7] [--criteria pr2,pr1,fr] [--boxes 2048]

The boxes are those of the scenario's bisection tree (its initial boxes bisected ``k``
more times, as the search does), ``--boxes`` of them drawn at random per depth ``k``;
every criterion sees the same boxes. CPU time is this process's (``time.process_time``),
after a warm-up call that loads the compiled kernels. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from smap_core.engine import certificates as cert
from smap_core.engine import search
from smap_core.engine.compute import build_problem
from smap_core.robot.robot import load_robot


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="spatial7")
    parser.add_argument("--criteria", default="pr2,pr1,fr")
    parser.add_argument("--boxes", type=int, default=2048)
    parser.add_argument("--depths", default="0,3,6,8")
    args = parser.parse_args()
    problem, _ = build_problem(args.scenario)
    model = load_robot(problem.robot).model
    rng = np.random.default_rng(0)
    lo0, hi0 = search.initial_boxes(problem)
    criteria = args.criteria.split(",")
    for c in criteria:  # warm-up: compiled kernels loaded or compiled
        cert.CRITERIA[c](model, lo0[:16], hi0[:16])
    print(f"scenario {args.scenario}: {len(lo0)} initial boxes, epsilon {problem.epsilon:g}; {args.boxes} boxes per depth\n")
    print("| bisections below the initial split | widest side [rad] | " + " | ".join(f"{c} certified | {c} us/box" for c in criteria) + " |")
    print("| ---: | ---: | " + " | ".join("---: | ---:" for _ in criteria) + " |")
    for depth in (int(d) for d in args.depths.split(",")):
        idx = rng.choice(len(lo0), size=args.boxes, replace=True)
        lo, hi = lo0[idx], hi0[idx]
        for _ in range(depth):  # one random child per bisection: boxes of this depth, spread over the region
            lo2, hi2 = search.bisect(lo, hi, problem.searched)
            pick = 2 * np.arange(len(lo)) + rng.integers(0, 2, len(lo))
            lo, hi = lo2[pick], hi2[pick]
        width = float(np.max(np.where(problem.searched, hi - lo, 0.0)))
        cells = [str(depth), f"{width:.3f}"]
        for c in criteria:
            t0 = time.process_time()
            ok = np.concatenate([cert.CRITERIA[c](model, lo[s : s + 1024], hi[s : s + 1024]) for s in range(0, len(lo), 1024)])
            dt = time.process_time() - t0
            cells += [f"{100 * ok.mean():.1f} %", f"{1e6 * dt / len(lo):.0f}"]
        print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
