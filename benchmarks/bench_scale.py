"""Maps at scale: a documented fraction of spatial6-fine, timed and extrapolated.

The sample is every ``--stride``-th task of spatial6-fine (default 128: tasks 0, 128, ...,
896, i.e. 8 of its 1024 tasks of 64 initial boxes, 1/128 of the region, spread over it).
Tasks are independent and fixed by the problem, so the full map's cost and size are
extrapolated as ``stride`` times the sample's. Printed:

* seconds, boxes evaluated per second per core, boxes stored, compressed file size
  (the sample's boxes written as a map file), with and without pruning;
* time growth as epsilon halves (the sample at 2 epsilon against epsilon);
* 1 worker (in-process) against the process pool with 2 workers, and Dask with 2 local
  workers;
* the overhead outside the criteria: checkpoint writes, assembly and map file writing
  for a synthetic map of ``--assembly-boxes`` boxes;
* peak RSS of this process and of its children;
* with ``--profile``: a cProfile of the sample's first tasks (1 worker), grouped by
  where the time goes.

Run: ``python benchmarks/bench_scale.py`` (about 5 minutes on 2 cores);
``--quick`` for a 2-task sample and no Dask.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import resource
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from smap_core.engine.compute import assemble_segments, make_cloud, search_tasks
from smap_core.engine.request import MapRequest, PruneOptions
from smap_core.engine.search import _volume

SCENARIO = "spatial6-fine"


def _rss_mib() -> tuple[float, float]:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return own, kids


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (pool workers, Dask nannies)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def run_sample(problem, tasks, *, backend="process"):
    t0 = time.perf_counter()
    c0 = _cpu()
    results = search_tasks(problem, tasks, backend=backend)
    wall = time.perf_counter() - t0
    cpu = _cpu() - c0
    evaluated = sum(int(r.evaluated.sum()) for r in results)
    stored = sum(len(r.status) for r in results)
    heuristic = sum(int((r.status == 1).sum()) for r in results)
    vol = sum(float(_volume(r.lower, r.upper, problem.searched).sum()) for r in results) / sum(r.volume for r in results)
    return dict(wall=wall, cpu=cpu, evaluated=evaluated, stored=stored, heuristic=heuristic, volume=vol, results=results)


def file_size_per_box(problem, frame, results) -> float:
    """Bytes per box of the sample's boxes written as a map file (format v1, Morton order)."""
    from smap_core.maps.smap import SMap

    lo = np.concatenate([r.lower for r in results])
    hi = np.concatenate([r.upper for r in results])
    st = np.concatenate([r.status for r in results])
    lo[:, -1], hi[:, -1] = frame.search_lower[-1], frame.search_upper[-1]
    m = SMap(lo, hi, st, joints=frame.robot.joint_names, search_lower=frame.search_lower, search_upper=frame.search_upper,
             searched=frame.searched, robot=problem.robot, robot_digest=frame.robot.digest, criterion=problem.criterion,
             epsilon=problem.epsilon, initial_splits=problem.initial_splits)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "sample.h5"
        m.save(path)
        return path.stat().st_size / max(1, len(st))


def assembly_overhead(problem, frame, boxes: int) -> dict:
    """Checkpoint writes, assembly and the final file for a synthetic map of ``boxes`` boxes."""
    from smap_core.engine.checkpoint import Checkpoint
    from smap_core.engine.search import TaskResult

    rng = np.random.default_rng(0)
    n = len(problem.lower)
    per_task = boxes // problem.n_tasks + 1
    lo0, hi0 = problem.lower, problem.upper
    w = (hi0 - lo0) / 64
    with tempfile.TemporaryDirectory() as d:
        ck = Checkpoint.create(Path(d) / "c.ckpt", {"bench": True}, None, every=1e9, max_rows=2_000_000)
        t0 = time.perf_counter()
        for t in range(problem.n_tasks):
            k = rng.integers(0, 64, (per_task, n))
            lower = lo0 + k * w
            ck.add(TaskResult(task=t, lower=lower, upper=lower + w, status=np.full(per_task, 2, np.uint8),
                              evaluated=np.array([per_task]), regular_volume=0.0, volume=1.0))
        ck.flush()
        t_ck = time.perf_counter() - t0
        t0 = time.perf_counter()
        smap = assemble_segments(problem, frame, ck.iter_segments, seconds=0.0, workers=1, scenario=SCENARIO)
        t_asm = time.perf_counter() - t0
        t0 = time.perf_counter()
        smap.save(Path(d) / "m.h5")
        t_save = time.perf_counter() - t0
        size = (Path(d) / "m.h5").stat().st_size
    return dict(boxes=per_task * problem.n_tasks, checkpoint=t_ck, assemble=t_asm, save=t_save, size=size)


def profile_summary(problem, tasks, top: int = 18) -> str:
    prof = cProfile.Profile()
    prof.enable()
    search_tasks(problem, tasks, backend="process")
    prof.disable()
    st = pstats.Stats(prof)
    total = sum(v[2] for v in st.stats.values())  # sum of tottime
    groups = {
        "criterion pa (Taylor models of A)": ("certificates.py", "pa"),
        "pre-pass sign change (float det J* at 11 points)": ("probes.py", "sign_change_candidates"),
        "proven_singular (interval det sign at 2 points)": ("probes.py", "proven_singular"),
        "search_unit (bisect, bookkeeping)": ("search.py", "search_unit"),
        "finish_task (merge, proofs)": ("search.py", "finish_task"),
        "pruning containment": ("pruning.py", "boxes_containing_points"),
    }
    lines = []
    cum = {(k[0], k[2]): v[3] for k, v in st.stats.items()}
    wall = max(v[3] for v in st.stats.values())
    for label, (file, fn) in groups.items():
        sec = sum(v for (f, name), v in cum.items() if f.endswith(file) and name == fn)
        lines.append(f"  {label:52s} {sec:7.2f} s cumulative ({100 * sec / wall:5.1f}%)")
    s = io.StringIO()
    pstats.Stats(prof, stream=s).sort_stats("tottime").print_stats(top)
    body = "\n".join(line for line in s.getvalue().splitlines() if line.strip() and ("/" in line or "ncalls" in line))
    return f"  total {wall:.2f} s (sum of tottime {total:.2f} s)\n" + "\n".join(lines) + "\n  top functions by own time:\n" + body


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stride", type=int, default=128, help="sample every STRIDE-th task (default 128)")
    ap.add_argument("--quick", action="store_true", help="2-task sample, no Dask, no epsilon growth")
    ap.add_argument("--profile", action="store_true", help="cProfile the first 2 sample tasks")
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--prune-starts", type=int, default=PruneOptions().starts)
    ap.add_argument("--assembly-boxes", type=int, default=2_000_000)
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    prepared = MapRequest.from_scenario(SCENARIO).prepare()
    problem, frame = prepared.problem, prepared.frame
    stride = args.stride
    tasks = list(range(0, problem.n_tasks, stride))
    if args.quick:
        tasks = tasks[:2]
    scale = problem.n_tasks / len(tasks)
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (wall times are distorted by other load; cpu-s are not)")
    print(f"{SCENARIO}: {problem.n_tasks} tasks of {problem.task_size} initial boxes; sample: {len(tasks)} tasks {tasks[:4]}{'...' if len(tasks) > 4 else ''} "
          f"(1/{scale:g} of the region); {os.cpu_count()} cores; criterion {problem.criterion}")

    def report(label, r, cores, extra_s=0.0):
        full_s = r["wall"] * scale + extra_s
        full_cpu = r["cpu"] * scale / 2 + extra_s  # on 2 dedicated cores
        print(f"  {label:30s} wall {r['wall']:6.1f} s, cpu {r['cpu']:6.1f} s -> full {full_s / 3600:5.2f} h wall as measured, "
              f"{full_cpu / 3600:5.2f} h on 2 free cores | evaluated {r['evaluated']:>8,} "
              f"({r['evaluated'] / r['wall'] / cores:5.0f} /s/core wall, {r['evaluated'] / r['cpu']:5.0f} /cpu-s) | stored {r['stored']:>7,} -> full {r['stored'] * scale / 1e6:6.2f} M "
              f"| heuristic {r['heuristic']:>6,} | map volume {100 * r['volume']:.2f}% of sample")

    base = run_sample(problem, tasks)
    report("1 worker (in-process)", base, 1)
    bpb = file_size_per_box(problem, frame, base["results"])
    print(f"  map file: {bpb:.1f} bytes/box -> full {bpb * base['stored'] * scale / 1e6:.0f} MB "
          f"({bpb * 200_000 / 1e6:.2f} MB per 200k boxes; paper 2.5 MB)")
    if not args.quick:
        pool2 = run_sample(problem, tasks, backend="pool:2")
        report("process pool, 2 workers", pool2, 2)
        print(f"    speed-up 1 -> 2 workers: {base['wall'] / pool2['wall']:.2f}x")
        if not args.no_dask:
            dk = run_sample(problem, tasks, backend="dask:2")
            report("Dask LocalCluster, 2 workers", dk, 2)
            same = all(np.array_equal(a.lower, b.lower) and np.array_equal(a.status, b.status)
                       for a, b in zip(sorted(pool2["results"], key=lambda r: r.task), sorted(dk["results"], key=lambda r: r.task)))
            print(f"    Dask vs pool: {pool2['wall'] / dk['wall']:.2f}x the pool's speed; identical boxes: {same}")
    t0 = time.perf_counter()
    cloud, pv, cst = make_cloud(problem, PruneOptions(starts=args.prune_starts))
    cloud_s = time.perf_counter() - t0
    pruned = run_sample(replace(problem, cloud=cloud, prune_volume=pv), tasks)
    print(f"  pruning: cloud of {len(cloud):,} points from {args.prune_starts:,} starts in {cloud_s:.1f} s (once, whole region), "
          f"prune volume {pv:.3g} rad^5 (2 levels above epsilon)")
    report("1 worker, pruned", pruned, 1, extra_s=cloud_s)
    print(f"    pruning: {base['wall'] / pruned['wall']:.2f}x faster, {base['evaluated'] / max(1, pruned['evaluated']):.2f}x fewer evaluations, "
          f"map volume x{pruned['volume'] / base['volume']:.2f}")
    if not args.quick:
        coarse_problem = MapRequest.from_scenario(SCENARIO, epsilon=2 * problem.epsilon).prepare().problem
        coarse = run_sample(coarse_problem, tasks)
        report(f"1 worker, epsilon {2 * problem.epsilon:.4f}", coarse, 1)
        print(f"    epsilon halved ({2 * problem.epsilon:.4f} -> {problem.epsilon:.4f}): time x{base['wall'] / coarse['wall']:.2f}, "
              f"evaluations x{base['evaluated'] / coarse['evaluated']:.2f}, stored x{base['stored'] / coarse['stored']:.2f}")
    ov = assembly_overhead(problem, frame, args.assembly_boxes)
    per_m = lambda s: s / ov["boxes"] * 1e6  # noqa: E731
    print(f"  outside the search, synthetic {ov['boxes']:,} boxes: checkpoint writes {ov['checkpoint']:.1f} s, assembly {ov['assemble']:.1f} s, "
          f"map file {ov['save']:.1f} s ({per_m(ov['checkpoint'] + ov['assemble'] + ov['save']):.1f} s per million boxes)")
    own, kids = _rss_mib()
    print(f"  peak RSS: this process {own:.0f} MiB, largest child {kids:.0f} MiB")
    if args.profile:
        print("profile (1 worker, cProfile, first 2 sample tasks):")
        print(profile_summary(problem, tasks[:2]))


if __name__ == "__main__":
    main()
