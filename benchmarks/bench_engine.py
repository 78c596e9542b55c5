"""Criteria side by side: time to the map, boxes evaluated and stored, map volume.

Run:  python benchmarks/bench_engine.py [--scenarios planar3,spatial6] [--criteria ia,tm,cf,pa2,pj2]
                                       [--workers 2] [--fine-tasks 8] [--timeout 900]

Each (scenario, criterion) is one ``compute_map`` call on the process pool. A run that
exceeds ``--timeout`` seconds is stopped and reported as such. ``--fine-tasks K`` also runs
K evenly spaced tasks of spatial6-fine (of its fixed task list) with the best criterion
and extrapolates to all tasks. Prints a markdown table with the paper's figures beside.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import signal
import time

import numpy as np

PAPER = {
    ("planar3", "ia"): "3,300 s (6 cores)",
    ("planar3", "tm"): "225 s (6 cores)",
    ("spatial6-fine", "ia"): "170 h (8 cores), ~200k boxes",
}


def _volume_fraction(smap) -> float:
    s = smap.searched
    box = np.prod(np.where(s, smap.upper - smap.lower, 1.0), axis=1).sum()
    return float(box / np.prod(np.where(s, smap.search_upper - smap.search_lower, 1.0)))


def _run(queue, scenario, criterion, workers):
    from smap_core.engine.compute import compute_map

    os.setpgrp()  # a group of its own with its pool workers: a timeout stops them all
    t0 = time.perf_counter()
    smap = compute_map(scenario, criterion=criterion, workers=workers)
    queue.put(dict(seconds=time.perf_counter() - t0, evaluated=smap.stats["boxes_evaluated"], stored=len(smap),
                   proven=int((smap.status == 2).sum()), volume=_volume_fraction(smap), certified=smap.stats["certified_fraction"]))


def run_one(scenario: str, criterion: str, workers: int, timeout: float) -> dict | None:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_run, args=(queue, scenario, criterion, workers))
    proc.start()
    try:
        return queue.get(timeout=timeout)
    except Exception:
        return None
    finally:
        if proc.is_alive():
            try:
                os.killpg(proc.pid, signal.SIGTERM)  # the runner and its pool workers
            except ProcessLookupError:
                pass
        proc.join()


def fine_fraction(criterion: str, k: int) -> dict:
    """K evenly spaced tasks of spatial6-fine, in this process (one core), extrapolated."""
    from smap_core.engine.compute import build_problem
    from smap_core.engine.search import _Evaluator, search_task

    problem, _ = build_problem("spatial6-fine", criterion=criterion)
    ev = _Evaluator(problem)
    tasks = np.unique(np.linspace(0, problem.n_tasks - 1, k).round().astype(int))
    t0 = time.process_time()
    evaluated = stored = 0
    for t in tasks:
        r = search_task(problem, int(t), ev)
        evaluated += int(r.evaluated.sum())
        stored += len(r.status)
    cpu = time.process_time() - t0
    scale = problem.n_tasks / len(tasks)
    return dict(tasks=len(tasks), of=problem.n_tasks, cpu=cpu, core_hours=cpu * scale / 3600, evaluated=evaluated * scale, stored=stored * scale, rate=evaluated / cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default="planar3,spatial6")
    parser.add_argument("--criteria", default="ia,tm,cf,pa1,pa2,pj2")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--timeout", type=float, default=900.0)
    parser.add_argument("--fine-tasks", type=int, default=0)
    parser.add_argument("--fine-criterion", default="pa2")
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} cores; workers {args.workers}; timeout {args.timeout:.0f} s per run\n")
    print("| scenario | criterion | seconds | boxes evaluated | boxes stored | proven singular | map volume | certified volume | paper |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |")
    for scenario in args.scenarios.split(","):
        for criterion in args.criteria.split(","):
            r = run_one(scenario, criterion, args.workers, args.timeout)
            paper = PAPER.get((scenario, criterion), "")
            if r is None:
                print(f"| {scenario} | {criterion} | > {args.timeout:.0f} (stopped) | | | | | | {paper} |", flush=True)
                continue
            print(f"| {scenario} | {criterion} | {r['seconds']:.1f} | {r['evaluated']:,} | {r['stored']:,} | {r['proven']:,} | "
                  f"{100 * r['volume']:.3f} % | {100 * r['certified']:.2f} % | {paper} |", flush=True)
    if args.fine_tasks:
        f = fine_fraction(args.fine_criterion, args.fine_tasks)
        print(f"\nspatial6-fine, criterion {args.fine_criterion}: {f['tasks']} of {f['of']} tasks in {f['cpu']:.1f} CPU s "
              f"({f['rate']:.0f} boxes evaluated per CPU second); extrapolated: {f['core_hours']:.2f} core-hours, "
              f"{f['evaluated']:,.0f} boxes evaluated, {f['stored']:,.0f} boxes stored")


if __name__ == "__main__":
    main()
