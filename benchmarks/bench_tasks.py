"""Criteria on the same few tasks of a scenario, in this process: CPU time, boxes, map volume.

Run:  python benchmarks/bench_tasks.py [--scenario spatial6-full] [--criteria pc2,pcs2]
                                       [--task-size 2] [--tasks 5] [--seed 0]

Splits the scenario's initial boxes into tasks of ``--task-size`` and runs ``--tasks`` of
them drawn at random (the same ones for every criterion), one after the other in this
process (``search.search_task``; kernels warmed first). Prints per criterion the CPU time
(``time.process_time``), the boxes evaluated and stored, the stored volume as a fraction
of the tasks' volume, and the extrapolation of the CPU time to all the scenario's tasks
(an estimate: tasks differ). A quick way to compare what a criterion costs and gains in a
whole search without computing the whole map.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from smap_core.engine import search
from smap_core.engine.compute import build_problem


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="spatial6-full")
    ap.add_argument("--criteria", default="pc2,pcs2")
    ap.add_argument("--task-size", type=int, default=2)
    ap.add_argument("--tasks", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print("| criterion | CPU s | boxes evaluated | stored | stored volume / tasks' volume | CPU s, all tasks (extrapolated) |")
    print("| --- | --- | --- | --- | --- | --- |")
    picks = None
    for name in args.criteria.split(","):
        problem, _ = build_problem(args.scenario, criterion=name, task_size=args.task_size)
        if picks is None:
            picks = np.sort(np.random.default_rng(args.seed).choice(problem.n_tasks, size=min(args.tasks, problem.n_tasks), replace=False))
        ev = search.make_evaluator(problem)
        search.warm(ev)
        lo, hi = search.initial_boxes(problem, 0, 2)
        ev.classify(lo, hi)
        t0 = time.process_time()
        results = [search.search_task(problem, int(t), ev) for t in picks]
        cpu = time.process_time() - t0
        s = problem.searched
        stored = sum(float(np.sum(np.prod(np.where(s, r.upper - r.lower, 1.0), axis=1))) for r in results)
        volume = sum(r.volume for r in results)
        evaluated = sum(int(np.sum(r.evaluated)) for r in results)
        print(f"| {name} | {cpu:.1f} | {evaluated:,} | {sum(len(r.lower) for r in results):,} | {100 * stored / volume:.1f} % | "
              f"{cpu * problem.n_tasks / len(picks):,.0f} |", flush=True)
    print(f"tasks {', '.join(map(str, picks))} of {problem.n_tasks} (task size {args.task_size})")


if __name__ == "__main__":
    main()
