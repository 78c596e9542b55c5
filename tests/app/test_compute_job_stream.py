"""Boxes streamed by a background computation (app/jobs/compute_job.py: BoxBatch, StreamedBoxes, on_boxes)."""

from __future__ import annotations

import threading

import numpy as np

from smap_core.engine.request import MapRequest
from app.jobs.compute_job import BoxBatch, ComputeJob, StreamedBoxes
from smap_core.engine.compute import StoredBoxes
from smap_core.maps.smap import load_map


def _stored(task, k, final, n=3, seed=0):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-1, 0, (k, n))
    return StoredBoxes(task, lo, lo + 0.1, np.full(k, 2 if final else 0, np.uint8), final)


def _rows(lower, upper, status):
    rows = np.concatenate([lower, upper, np.asarray(status, np.float64)[:, None]], axis=1)
    return rows[np.lexsort(rows.T[::-1])]


def test_final_boxes_replace_their_task_leaves():
    s = StreamedBoxes(3)
    s.add(BoxBatch.of([_stored(0, 4, False, seed=1), _stored(1, 3, False, seed=2)], 3))
    assert len(s) == 7 and not s.arrays.final.any()
    # task 0 ends; task 1 sends more leaves, task 2 starts and ends within the batch
    t0 = _stored(0, 2, True, seed=3)
    s.add(BoxBatch.of([t0, _stored(1, 1, False, seed=4), _stored(2, 5, False, seed=5), _stored(2, 1, True, seed=6)], 3))
    a = s.arrays
    assert sorted(a.task.tolist()) == [0, 0, 1, 1, 1, 1, 2]
    np.testing.assert_array_equal(a.lower[a.task == 0], t0.lower)
    assert a.final[a.task == 0].all() and a.final[a.task == 2].all() and not a.final[a.task == 1].any()
    assert s.batches == 2
    assert len(BoxBatch.of([], 3)) == 0


def test_compute_job_streams_every_box_before_done(tmp_path):
    """A job's streamed boxes, at the end, are the saved map's boxes, and all arrive before ``on_done``."""
    streamed = StreamedBoxes(3)
    order: list[str] = []
    done = threading.Event()
    out: dict = {}

    def on_boxes(batch):
        streamed.add(batch)
        order.append("boxes")

    def on_done(path):
        order.append("done")
        out["path"] = path
        done.set()

    # small tasks and units: several tasks, each many units, so leaves come before their task's boxes
    job = ComputeJob(MapRequest(robot="planar3", lower=[-0.5, -0.5, -0.3], upper=[0.5, 0.5, 0.3], epsilon=0.05,
                                initial_splits=3, search_last=True, task_size=2, unit_budget=16), "process",
                     on_progress=lambda p: None, on_done=on_done, on_error=lambda m: (out.update(error=m), done.set()),
                     on_boxes=on_boxes, stream_interval=0.0, folder=str(tmp_path))
    assert done.wait(120), "the computation did not finish"
    assert "error" not in out, out.get("error")
    assert order[-1] == "done" and order.count("boxes") >= 2
    smap = load_map(out["path"])
    a = streamed.arrays
    assert a.final.all()  # every task ended: only final boxes remain
    np.testing.assert_array_equal(_rows(a.lower, a.upper, a.status), _rows(smap.lower, smap.upper, smap.status))
    out["path"].unlink()
    assert not job.running
