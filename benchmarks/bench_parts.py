"""The whole robot's search on a few random parts of its joint space, in one process.

Run:  python benchmarks/bench_parts.py [--seed 0] [--parts 8] [CRITERION@ATTEMPT_WIDTH[/no-reach] ...]
      python benchmarks/bench_parts.py --seed 0 --parts 8 pcs3@0.2 pcs3r@0.2 pcs3r@0.38
      python benchmarks/bench_parts.py --seed 0 --parts 8 pcs3r@0.38/no-reach pcs3r@0.38

The scenario ``spatial6-full`` with 2^14 initial boxes in tasks of 64: 256 tasks of 1/256
of the joint space each (the bisection tree is the scenario's, so the boxes a task stores
are those the whole search stores there, for any attempt width at most the width of the
initial boxes). ``--parts`` tasks drawn with ``--seed``, searched one after the other by
``search_task`` on one core, for each criterion and attempt width given (default: the
shipped criterion and the one before it). Prints per configuration: the seconds, the
boxes evaluated, the boxes stored, the map's volume as a fraction of the parts and its
proven-singular part, and the ``pj`` tests run (counted in place: on a shared machine
the count is the figure that does not drift). ``/no-reach``: ``pcs3r`` trying every box
(``certificates.REACH_RADIUS`` and ``REACH_FINEST`` set so that no box is left untried or
reordered), as before the reach rule. The parts differ: a few of them foretell the whole
run only roughly.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
import warnings

import numpy as np

from smap_core.engine import certificates as cert
from smap_core.engine import search
from smap_core.engine.request import MapRequest

TESTS = [0]
_pj = cert.pj


def _counted_pj(model, lo, hi, **kw):
    TESTS[0] += len(lo)
    return _pj(model, lo, hi, **kw)


def whole_robot_parts(seed: int, count: int) -> tuple[search.SearchProblem, np.ndarray]:
    """``spatial6-full`` in 256 tasks of 64 initial boxes (of 2^14), and ``count`` of those
    tasks drawn with ``seed``."""
    base = MapRequest.from_scenario("spatial6-full").prepare().problem
    base = dataclasses.replace(base, initial_splits=14, task_size=64)
    return base, np.random.default_rng(seed).choice(base.n_tasks, count, replace=False)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("configs", nargs="*", default=["pcs3@0.2", "pcs3r@0.38"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--parts", type=int, default=8)
    args = p.parse_args()
    base, tasks = whole_robot_parts(args.seed, args.parts)
    print(f"{args.parts} of {base.n_tasks} parts, seed {args.seed}: tasks {sorted(int(t) for t in tasks)}")
    print("| criterion @ attempt width | seconds | `pj` tests | boxes evaluated | boxes stored | map volume | proven singular |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    cert.pj = _counted_pj
    reach = cert.REACH_RADIUS, cert.REACH_FINEST
    for config in args.configs:
        config_name, _, option = config.partition("/")
        criterion, width = config_name.split("@")
        cert.REACH_RADIUS, cert.REACH_FINEST = (np.inf, 0.0) if option == "no-reach" else reach
        prob = dataclasses.replace(base, criterion=criterion, attempt_width=float(width))
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            ev = search.make_evaluator(prob)
            search.warm(ev)
            TESTS[0] = 0  # the warm-up's box is not the parts'
            seconds, evaluated, stored, volume, total, proven = 0.0, 0, 0, 0.0, 0.0, 0.0
            for t in tasks:
                t0 = time.perf_counter()
                r = search.search_task(prob, int(t), ev)
                seconds += time.perf_counter() - t0
                v = np.prod(np.where(prob.searched, r.upper - r.lower, 1.0), axis=1)
                evaluated += int(r.evaluated.sum())
                stored += len(r.lower)
                volume += float(v.sum())
                proven += float(v[r.status == search.PROVEN].sum())
                total += r.volume
        print(f"| {config} | {seconds:.1f} | {TESTS[0]:,} | {evaluated:,} | {stored:,} | {100 * volume / total:.3f} % | {100 * proven / total:.3f} % |", flush=True)


if __name__ == "__main__":
    main()
