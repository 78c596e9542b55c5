"""Profile one search task of a scenario in this process: CPU time per box, and cProfile.

    python benchmarks/profile_task.py --scenario planar3 --criterion ia --task 8 [--profile] [--lines 30]
    python benchmarks/profile_task.py --scenario planar3 --task all --profile   # the whole map, one core

The task is run once before it is timed (``--no-warm`` to skip), so that numba's
compilation or cache loading is not in the figures.

The figures of "Where the time goes" in benchmarks/RESULTS.md come from this script.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

from smap_core.engine import search
from smap_core.engine.compute import build_problem


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="planar3")
    ap.add_argument("--criterion", default="pa2")
    ap.add_argument("--task", default="1", help="a task number, or 'all' (every task of the scenario in turn)")
    ap.add_argument("--batch-size", type=int, default=2048)
    ap.add_argument("--profile", action="store_true", help="print the most expensive calls (cumulative)")
    ap.add_argument("--lines", type=int, default=30, help="how many calls --profile prints")
    ap.add_argument("--no-warm", dest="warm", action="store_false", help="do not run the task once before timing it")
    args = ap.parse_args()
    problem, _ = build_problem(args.scenario, criterion=args.criterion, batch_size=args.batch_size)
    ev = search._Evaluator(problem)
    lo, hi = search.initial_boxes(problem, 0, 4)
    ev.classify(lo, hi)  # compile and warm up outside the timing
    tasks = range(problem.n_tasks) if args.task == "all" else [int(args.task)]
    if args.warm:
        search.search_task(problem, tasks[0], ev)  # every kernel the task needs, compiled (or loaded) first
    prof = cProfile.Profile() if args.profile else None
    t0 = time.process_time()
    if prof:
        prof.enable()
    results = [search.search_task(problem, t, ev) for t in tasks]
    if prof:
        prof.disable()
    cpu = time.process_time() - t0
    n = sum(int(r.evaluated.sum()) for r in results)
    stored = sum(len(r.lower) for r in results)
    print(f"{args.scenario} {args.criterion} task {args.task} of {problem.n_tasks}: {n:,} boxes evaluated, "
          f"{stored:,} stored, {cpu:.2f} s CPU, {cpu / max(n, 1) * 1e6:.2f} us per box")
    if prof:
        pstats.Stats(prof).sort_stats("cumtime").print_stats(args.lines)


if __name__ == "__main__":
    main()
