"""Criteria side by side: time to the map, boxes evaluated and stored, map volume.

Run:  python benchmarks/bench_engine.py [--scenarios planar3,spatial6] [--criteria ia,tm,cf,pa2,pj2]
                                       [--workers 2] [--fine-tasks 8] [--timeout 900]
      python benchmarks/bench_engine.py --baseline 419a185 --scenarios planar3,spatial6 --criteria pa2,pj2 --repeat 2
      python benchmarks/bench_engine.py --baseline 419a185 --scenarios planar3,spatial6 --criteria default --repeat 2

``--criteria default`` runs each engine with its own default criterion (``pa2`` at 419a185,
``pc2`` at 14e7a74; now the scenario's criterion, else ``pc2r``), the map a user gets from ``smap compute``.

Each (scenario, criterion) is one ``compute_map`` call on the process pool, in a fresh
interpreter. A run that exceeds ``--timeout`` seconds is stopped (with its pool workers)
and reported as such. ``--fine-tasks K`` also runs K evenly spaced tasks of spatial6-fine
(of its fixed task list) with the best criterion and extrapolates to all tasks. Prints a
markdown table with the paper's figures beside.

``--baseline COMMIT`` measures the engine of that commit beside this tree's, in the same
run: the commit is extracted with ``git archive`` into ``~/.cache/smap-bench/<commit>``
(kept, so its numba cache survives between runs; ``--baseline-path DIR`` uses an existing
checkout instead) and run with ``PYTHONPATH`` pointing at it. Baseline and current runs
alternate (``--repeat`` rounds) so that both share the machine's load; before the timed
runs each tree computes the map once at 4 x epsilon (in one process, full batches), which
compiles or loads its kernels. The table
gives, per engine: the best wall time, the CPU time of that run (the process and its pool
workers: steadier than wall time on a shared machine), boxes evaluated per second per core
(``boxes / (wall time x workers)``), the map volume, and the ratios baseline / current. ``uptime``'s
load average is printed before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

PAPER = {
    ("planar3", "ia"): "3,300 s (6 cores)",
    ("planar3", "tm"): "225 s (6 cores)",
    ("spatial6-fine", "ia"): "170 h (8 cores), ~200k boxes",
}
ROOT = Path(__file__).resolve().parent.parent

_RUNNER = r"""
import json, sys, time
import numpy as np
try:
    from smap_core.engine.compute import compute_map
except ImportError:  # the flat layout of older commits
    from smap_core.compute import compute_map
try:  # the request and backend values; the keyword call before them
    from smap_core.engine.request import MapRequest

    def run(scenario, workers, **kw):
        return compute_map(MapRequest.from_scenario(scenario, **kw), backend="process" if workers == 1 else f"pool:{workers}")
except ImportError:
    def run(scenario, workers, **kw):
        return compute_map(scenario, workers=workers, **kw)
scenario, criterion, workers, warm = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4] == "1"
criterion = None if criterion == "default" else criterion  # each engine's own default
if warm:  # a coarser map, on full batches: compiles every kernel the run needs (numba's disk cache)
    import tomllib
    eps = tomllib.load(open(f"assets/scenarios/{scenario}.toml", "rb"))["scenario"]["epsilon"]
    run(scenario, 1, criterion=criterion, epsilon=4 * eps)
    sys.exit(0)
t0 = time.perf_counter()
smap = run(scenario, workers, criterion=criterion)
seconds = time.perf_counter() - t0
s = smap.searched
box = np.prod(np.where(s, smap.upper - smap.lower, 1.0), axis=1).sum()
volume = float(box / np.prod(np.where(s, smap.search_upper - smap.search_lower, 1.0)))
print("RESULT " + json.dumps(dict(seconds=seconds, criterion=smap.criterion, evaluated=int(smap.stats["boxes_evaluated"]), stored=len(smap),
      proven=int((smap.status == 2).sum()), volume=volume, certified=float(smap.stats["certified_fraction"]))))
"""


def _spawn(args: list[str], tree: Path, timeout: float) -> tuple[str | None, str, float]:
    """Run the runner with ``args`` on the code in ``tree``: ``(stdout or None on timeout,
    stderr, CPU seconds of the process and its pool workers)``."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    # A session of its own: a timeout stops the runner and its pool workers together.
    proc = subprocess.Popen([sys.executable, "-c", _RUNNER, *args], env=env, cwd=str(tree), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 15)
        proc.communicate()
        return None, "", 0.0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return out, err, cpu


def run_one(scenario: str, criterion: str, workers: int, timeout: float, tree: Path = ROOT, warm: bool = False) -> dict | None:
    """One ``compute_map`` in a fresh interpreter on the code in ``tree``; None on timeout or failure.

    ``warm``: a separate interpreter first computes the map at 4 x epsilon (one process,
    full batches), which compiles every kernel the run needs into numba's on-disk cache;
    the timed run then loads them, as any later run would."""
    if warm:
        _spawn([scenario, criterion, str(workers), "1"], tree, timeout + 600)
    out, err, cpu = _spawn([scenario, criterion, str(workers), "0"], tree, timeout)
    for line in (out or "").splitlines():
        if line.startswith("RESULT "):
            return dict(json.loads(line[7:]), cpu=cpu)
    if out is not None:
        print(f"run failed ({tree}, {scenario}, {criterion}): {err.strip().splitlines()[-1:]}", file=sys.stderr)
    return None


def baseline_tree(commit: str) -> Path:
    """A checkout of ``commit`` (``git archive``) under ``~/.cache/smap-bench``, made once."""
    sha = subprocess.run(["git", "rev-parse", "--verify", commit + "^{commit}"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    dest = Path.home() / ".cache" / "smap-bench" / sha[:12]
    if not (dest / "smap_core").is_dir():
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=dest.parent))
        archive = subprocess.run(["git", "archive", sha], cwd=ROOT, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive, check=True)
        tmp.rename(dest)
    return dest


def fine_fraction(criterion: str, k: int) -> dict:
    """K evenly spaced tasks of spatial6-fine, in this process (one core), extrapolated."""
    from smap_core.engine.request import MapRequest
    from smap_core.engine.search import _Evaluator, search_task

    problem = MapRequest.from_scenario("spatial6-fine", criterion=criterion).prepare().problem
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


def round_order(rnd: int) -> tuple[str, str]:
    """Who runs first in round ``rnd``: baseline and current take turns, so both share the load."""
    return ("baseline", "current") if rnd % 2 == 0 else ("current", "baseline")


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "(uptime unavailable)"


def compare(args: argparse.Namespace) -> None:
    """Baseline and current engines, alternating, per scenario and criterion."""
    base = Path(args.baseline_path) if args.baseline_path else baseline_tree(args.baseline)
    label = args.baseline or str(base)
    trees = {"baseline": base, "current": ROOT}
    print(f"machine: {os.cpu_count()} cores; workers {args.workers}; {args.repeat} alternating round(s); baseline {label} at {base}")
    print(f"load before: {_uptime()}\n")
    rows = []
    for scenario in args.scenarios.split(","):
        for criterion in args.criteria.split(","):
            runs: dict[str, list[dict]] = {"baseline": [], "current": []}
            for rnd in range(args.repeat):
                for who in round_order(rnd):
                    r = run_one(scenario, criterion, args.workers, args.timeout, trees[who], warm=rnd == 0)
                    if r is not None:
                        runs[who].append(r)
                    secs = f"{r['seconds']:.1f} s wall, {r['cpu']:.1f} s CPU" if r else "stopped"
                    print(f"  {scenario} {criterion} {who} round {rnd + 1}: {secs}", flush=True)
            rows.append((scenario, criterion, runs))
    print(f"\nload after: {_uptime()}\n")
    print(f"| scenario | criterion | wall s {label} | wall s current | ratio | CPU s {label} | CPU s current | CPU ratio "
          f"| boxes/s/core {label} | boxes/s/core current | map volume {label} | map volume current | boxes stored {label} / current |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for scenario, criterion, runs in rows:
        best = {}
        for who in ("baseline", "current"):
            best[who] = min(runs[who], key=lambda r: r["seconds"]) if runs[who] else None
        b, c = best["baseline"], best["current"]
        fmt_s = lambda r: f"{r['seconds']:.1f}" if r else "stopped"  # noqa: E731
        rate = lambda r: f"{r['evaluated'] / (r['seconds'] * args.workers):,.0f}" if r else ""  # noqa: E731
        vol = lambda r: f"{100 * r['volume']:.3f} %" if r else ""  # noqa: E731
        ratio = f"{b['seconds'] / c['seconds']:.2f}x" if b and c else ""
        cpu = lambda r: f"{r['cpu']:.1f}" if r else ""  # noqa: E731
        cpu_ratio = f"{b['cpu'] / c['cpu']:.2f}x" if b and c and c["cpu"] > 0 else ""
        stored = f"{b['stored']:,} / {c['stored']:,}" if b and c else ""
        if criterion == "default" and b and c:
            criterion = f"default ({b.get('criterion', '?')} / {c.get('criterion', '?')})"
        cells = [scenario, criterion, fmt_s(b), fmt_s(c), ratio, cpu(b), cpu(c), cpu_ratio, rate(b), rate(c), vol(b), vol(c), stored]
        print("| " + " | ".join(cells) + " |")
    print("\nall runs (seconds):")
    for scenario, criterion, runs in rows:
        for who in ("baseline", "current"):
            times = ", ".join(f"{r['seconds']:.1f} (CPU {r['cpu']:.1f})" for r in runs[who]) or "none"
            print(f"  {scenario} {criterion} {who}: {times}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default="planar3,spatial6")
    parser.add_argument("--criteria", default="ia,tm,cf,pa1,pa2,pj2")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--timeout", type=float, default=900.0)
    parser.add_argument("--fine-tasks", type=int, default=0)
    parser.add_argument("--fine-criterion", default="pa2")
    parser.add_argument("--baseline", default=None, help="a git commit whose engine is measured beside this tree's")
    parser.add_argument("--baseline-path", default=None, help="an existing checkout to use as the baseline")
    parser.add_argument("--repeat", type=int, default=1, help="alternating rounds of baseline and current (best time kept)")
    args = parser.parse_args()
    if args.baseline or args.baseline_path:
        compare(args)
        return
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
