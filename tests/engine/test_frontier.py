"""Frontier splitting: work units of bounded size give the unsplit map box for box, report
progress while they run, checkpoint their open frontier (kill -9, then --resume, gives the
uninterrupted map), and a checkpoint of another engine version is refused."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import assert_same_map

from smap_core.engine.checkpoint import Checkpoint, default_path
from reference_search import reference_search_task

from smap_core.engine.compute import _MemoryStore, assemble_segments, compute_map
from smap_core.engine.request import MapRequest
from smap_core.engine.schedule import MAX_BOXES, estimate_boxes
from smap_core.engine.search import merge_leaves, search_task
from smap_core.errors import SmapError
from smap_core.maps.smap import load_map

SMALL = MapRequest.from_scenario("spatial6-small", epsilon=0.05)


def _unsplit(request: MapRequest, search=reference_search_task):
    """The map of one whole-task search per task, no units: by default the reference search
    (``reference_search.reference_search_task``: its own loop and its own merge)."""
    prepared = request.prepare()
    problem = prepared.problem
    store = _MemoryStore()
    for t in range(problem.n_tasks):
        store.add(search(problem, t))
    return assemble_segments(problem, prepared.frame, store.segments, seconds=0.0, workers=1, scenario=request.scenario)


@pytest.mark.parametrize("request_, budget", [(MapRequest.from_scenario("planar3", epsilon=0.1), 64), (SMALL, 16)])
def test_split_map_equals_the_unsplit_map(request_, budget):
    ref = _unsplit(request_)
    one = compute_map(request_.replace(unit_budget=budget), backend="process")
    two = compute_map(request_.replace(unit_budget=budget), backend="pool:2")
    n_tasks = request_.prepare().problem.n_tasks
    assert one.stats["units"] > 3 * n_tasks, "the budget did not split the tasks: the test proves nothing"
    for m in (one, two):
        assert_same_map(m, ref)


def test_an_unbounded_budget_runs_one_unit_per_task():
    whole = compute_map(SMALL.replace(unit_budget=10**9), backend="process")
    assert whole.stats["units"] == SMALL.prepare().problem.n_tasks
    assert_same_map(whole, _unsplit(SMALL))
    assert_same_map(whole, _unsplit(SMALL, search_task))  # search_task: one unbudgeted unit, then finish_task


def test_merge_restores_parents_bit_for_bit():
    # Four leaves: the two children of node 0 at depth 1 merge into the initial box, whose
    # sibling (initial box 1) is not full; two grandchildren whose siblings are missing stay.
    lo = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0], [1.0, 0.25]])
    hi = np.array([[0.5, 1.0], [1.0, 1.0], [1.5, 0.25], [1.5, 0.5]])
    lower, upper, status = merge_leaves(lo, hi, np.array([0, 2, 1, 0], np.uint8), np.array([0, 0, 1, 1]), np.array([1, 1, 2, 2]), np.array([0, 1, 0, 3]))
    np.testing.assert_array_equal(lower, [[0.0, 0.0], [1.0, 0.0], [1.0, 0.25]])
    np.testing.assert_array_equal(upper, [[1.0, 1.0], [1.5, 0.25], [1.5, 0.5]])
    np.testing.assert_array_equal(status, [2, 1, 0])


def _random_leaves(rng, initial: int, depth_max: int):
    """The leaves of a random bisection tree of the interval [initial, initial + 1] (one
    coordinate), as (lower, upper, initial, depth, code) rows."""
    rows, todo = [], [(float(initial), float(initial) + 1.0, 0, 0)]
    while todo:
        lo, hi, d, c = todo.pop()
        # bushy near the top, then single deep paths (child 0 goes on), so the tree stays small
        if d < depth_max and (d < 3 or (d < 8 and rng.random() < 0.6) or (d >= 8 and c % 2 == 0 and rng.random() < 0.97)):
            mid = 0.5 * (lo + hi)
            todo += [(lo, mid, d + 1, 2 * c), (mid, hi, d + 1, 2 * c + 1)]
        else:
            rows.append((lo, hi, initial, d, c))
    return rows


def _reference_merge(rows, status):
    """Maximal full nodes (a stored leaf, or both children full), by depth, initial box and
    path: the brute-force definition of ``merge_leaves``."""
    full = {(r[2], r[3], r[4]): (r[0], r[1], s) for r, s in zip(rows, status)}
    for d in range(max(r[3] for r in rows), 0, -1):
        for (i, dd, c) in [k for k in full if k[1] == d and k[2] % 2 == 0]:
            if (i, d, c + 1) in full:
                (lo, _, s0), (_, hi, s1) = full[(i, d, c)], full[(i, d, c + 1)]
                full[(i, d - 1, c // 2)] = (lo, hi, max(s0, s1))
    top = [k for k in full if k[1] == 0 or not ((k[0], k[1] - 1, k[2] // 2) in full and (k[0], k[1], k[2] ^ 1) in full)]
    return [full[k] + k for k in sorted(top, key=lambda k: (k[1], k[0], k[2]))]


@pytest.mark.parametrize("initial, depth_max", [(5, 20), (2**23, 45)])  # the second orders by two keys (24 + 45 bits)
def test_merge_is_the_maximal_full_nodes_in_order(initial, depth_max):
    rng = np.random.default_rng(initial)
    rows = _random_leaves(rng, initial, depth_max) + _random_leaves(rng, initial + 1, depth_max)
    rows = [rows[k] for k in rng.permutation(len(rows)) if rng.random() < 0.9]  # any order, some leaves missing
    status = rng.integers(0, 3, len(rows)).astype(np.uint8)
    lo, hi = np.array([[r[0]] for r in rows]), np.array([[r[1]] for r in rows])
    ini, depth, code = (np.array([r[k] for r in rows], dtype=np.int64) for k in (2, 3, 4))
    lower, upper, st = merge_leaves(lo, hi, status, ini, depth, code)
    ref = _reference_merge(rows, status)
    assert len(ref) < len(rows)  # some merged
    np.testing.assert_array_equal(lower[:, 0], [r[0] for r in ref])
    np.testing.assert_array_equal(upper[:, 0], [r[1] for r in ref])
    np.testing.assert_array_equal(st, [r[2] for r in ref])


def test_progress_is_reported_while_units_run():
    calls, stamps = [], []

    def progress(p):
        calls.append(p)
        stamps.append(time.monotonic())

    t0 = time.monotonic()
    interval = 0.02  # short, so that even a fast run spans many intervals
    smap = compute_map(SMALL.replace(unit_budget=8), backend="pool:2", progress=progress, progress_interval=interval)
    elapsed = time.monotonic() - t0
    assert elapsed > 10 * interval, "the run was too short to show periodic progress"
    before_any_task = [p for p in calls if p.tasks_done == 0 and p.boxes_evaluated > 0]
    assert before_any_task, "no progress with boxes evaluated before the first task finished"
    evaluated = [p.boxes_evaluated for p in calls]
    assert evaluated == sorted(evaluated) and len(set(evaluated)) > 5
    assert max(np.diff([t0, *stamps])) < interval + 2.0, "a gap between progress reports is far over the interval"
    assert calls[-1].boxes_evaluated == smap.stats["boxes_evaluated"]
    assert any(p.boxes_open > 0 for p in calls) and calls[-1].boxes_open == 0
    assert all(p.estimated_total and p.estimated_total > 0 for p in calls)


def test_engine_estimate_is_within_a_factor_of_the_measured_count():
    est = estimate_boxes(SMALL.prepare().problem)
    measured = compute_map(SMALL, backend="process").stats["boxes_evaluated"]
    assert measured / 3 < est["boxes"] < 3 * measured


def _smap(*args: str, cwd: Path, **kw) -> subprocess.Popen:
    code = "import sys; from smap_core.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.Popen([sys.executable, "-c", code, *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def test_kill_9_with_an_open_frontier_then_resume(tmp_path):
    ref = compute_map(MapRequest.from_scenario("spatial6-small"), backend="process")
    out = tmp_path / "m.h5"
    ck = default_path(out)
    args = ["compute", "spatial6-small", "--unit-budget", "16", "-q", "-o", str(out)]
    proc = _smap(*args, "--workers", "2", "--checkpoint-every", "0.01", cwd=tmp_path, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(ck.glob("units-*.h5"))) < 3 and proc.poll() is None:
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be killed: " + proc.communicate()[1]
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not out.exists()
    prepared = MapRequest.from_scenario("spatial6-small", unit_budget=16).prepare()
    problem = prepared.problem
    saved = Checkpoint.open(ck, prepared.identity())
    open_units = sum(len(v) for v in saved.open_units.values())
    assert open_units > 0, "the checkpoint holds no open frontier"
    assert len(saved.completed) < problem.n_tasks
    resumed = _smap(*args, "--workers", "2", "--resume", cwd=tmp_path)
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    got = load_map(out)
    assert_same_map(got, ref)


def test_resume_across_an_engine_change_is_refused(tmp_path):
    ck = tmp_path / "c.ckpt"
    compute_map(SMALL, backend="process", checkpoint=ck)
    with h5py.File(ck / "problem.h5", "r+") as f:
        ident = json.loads(f.attrs["identity"])
        ident["engine_digest"] = "0" * 64
        f.attrs["identity"] = json.dumps(ident, sort_keys=True)
    before = sorted(p.name for p in ck.iterdir())
    with pytest.raises(SmapError, match="another engine version"):
        compute_map(SMALL, backend="process", checkpoint=ck, resume=True)
    out = tmp_path / "x.h5"
    proc = _smap("compute", "spatial6-small", "--epsilon", "0.05", "--resume", "--checkpoint", str(ck), "-q", "-o", str(out), cwd=tmp_path)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "another engine version" in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists() and sorted(p.name for p in ck.iterdir()) == before


def test_an_epsilon_over_a_billion_boxes_is_refused_unless_forced(tmp_path):
    out = tmp_path / "x.h5"
    proc = _smap("compute", "spatial6-full", "--epsilon", "0.02", "-q", "-o", str(out), cwd=tmp_path)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and len(err.strip().splitlines()) == 1, err
    assert "--force" in err and "boxes" in err
    assert not out.exists() and not default_path(out).exists()
    with pytest.raises(SmapError, match="would need about"):
        compute_map(MapRequest.from_scenario("spatial6-full", epsilon=0.02), backend="process", max_boxes=MAX_BOXES)


def test_leaf_samples_are_fresh_values_and_give_the_same_statuses():
    """The float ``det J*`` that a unit keeps at its leaves' centres and corners (and that
    ``merge_leaves`` carries to merged parents, their corners from the children) is bit
    for bit a fresh evaluation at ``probes.sample_points``; a task finished from them has
    the statuses of one finished without them (every point evaluated anew)."""
    from smap_core.engine import probes, search

    problem = MapRequest.from_scenario("planar3", epsilon=0.02).prepare().problem
    ev = search._Evaluator(problem)
    checked = merged = 0
    for task in (1, 3, 9):
        unit = search.search_unit(problem, search.task_unit(problem, task), ev)
        assert unit.samples is not None and len(unit.samples) == len(unit.status) > 0
        fresh = ev.robot.det_generalized_jacobian(probes.sample_points(unit.lower, unit.upper).reshape(-1, 3)).reshape(unit.samples.shape)
        known = ~np.isnan(unit.samples)
        assert known.mean() > 0.9
        np.testing.assert_array_equal(unit.samples[known].view(np.int64), fresh[known].view(np.int64))
        axes = ev.corner_axes(unit.lower, unit.upper)
        lo, hi, st, sm = merge_leaves(unit.lower, unit.upper, unit.status, unit.initial, unit.depth, unit.code, samples=unit.samples, axes=axes)
        ref = merge_leaves(unit.lower, unit.upper, unit.status, unit.initial, unit.depth, unit.code)
        for a, b in zip((lo, hi, st), ref):
            np.testing.assert_array_equal(a, b)
        fresh = ev.robot.det_generalized_jacobian(probes.sample_points(lo, hi).reshape(-1, 3)).reshape(sm.shape)
        known = ~np.isnan(sm)
        np.testing.assert_array_equal(sm[known].view(np.int64), fresh[known].view(np.int64))
        merged += int(np.isnan(sm[:, 0]).sum())
        with_samples = search.finish_task(problem, task, [unit], ev)
        without = search.finish_task(problem, task, [search.UnitResult(**{**unit.__dict__, "samples": None})], ev)
        np.testing.assert_array_equal(with_samples.status, without.status)
        assert (with_samples.status == 2).any()
        checked += len(sm)
    assert merged > 0 and checked > 1000, "no merged parent: the test proves little"


def test_finishing_a_task_in_parts_gives_the_same_map(monkeypatch):
    """Every task finished in two jobs, each proving half of its singular boxes
    (``schedule.FINISH_SPLIT_BOXES`` 1), on one process and on the pool: the map of the
    reference search, box for box and status for status."""
    from smap_core.engine import schedule

    request = MapRequest.from_scenario("planar3", epsilon=0.05)
    ref = _unsplit(request)
    assert (ref.status == 2).sum() > 100
    seen = []
    real = schedule.finish_jobs
    monkeypatch.setattr(schedule, "FINISH_SPLIT_BOXES", 1)
    monkeypatch.setattr(schedule, "finish_jobs", lambda *a: seen.append(len(real(*a))) or real(*a))
    for backend in ("process", "pool:2"):
        assert_same_map(compute_map(request, backend=backend), ref)
    assert seen.count(2) >= 4  # tasks with two undecided boxes or more were split
