"""Checkpoint and resume: ``kill -9`` mid-run then ``--resume`` gives the uninterrupted map;
foreign checkpoints are refused; a crashed worker is replaced; a full disk keeps the
previous checkpoint."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import assert_same_map

from smap_core.engine.checkpoint import Checkpoint, default_path
from smap_core.engine.compute import compute_map
from smap_core.engine.request import MapRequest
from smap_core.errors import SmapError
from smap_core.maps.smap import load_map

ARGS = ["spatial6-small", "--epsilon", "0.05"]
REQ = MapRequest.from_scenario("spatial6-small", epsilon=0.05)


def _smap(*args: str, cwd: Path, **kw) -> subprocess.Popen:
    code = "import sys; from smap_core.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.Popen([sys.executable, "-c", code, *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


@pytest.fixture(scope="module")
def reference():
    return compute_map(REQ, backend="process")


def test_kill_9_then_resume_gives_the_same_map(tmp_path, reference):
    out = tmp_path / "m.h5"
    ck = default_path(out)
    proc = _smap("compute", *ARGS, "--workers", "2", "--checkpoint-every", "0.01", "-q", "-o", str(out), cwd=tmp_path, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(ck.glob("part-*.h5"))) < 2 and proc.poll() is None:
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be killed: " + proc.communicate()[1]
    os.killpg(proc.pid, signal.SIGKILL)  # the CLI and its pool workers
    proc.wait()
    assert not out.exists()
    done = len(Checkpoint.open(ck, REQ.prepare().identity()).completed)
    assert 0 < done < REQ.prepare().problem.n_tasks
    # a run without --resume refuses to overwrite the unfinished checkpoint
    refuse = _smap("compute", *ARGS, "--workers", "1", "-q", "-o", str(out), cwd=tmp_path)
    _, err = refuse.communicate(timeout=120)
    assert refuse.returncode == 2 and "--resume" in err and len(err.strip().splitlines()) == 1
    resumed = _smap("compute", *ARGS, "--workers", "2", "--resume", "-q", "-o", str(out), cwd=tmp_path)
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    assert_same_map(load_map(out), reference)
    assert not ck.exists(), "the checkpoint is removed once the map is written"


def test_foreign_checkpoint_is_refused(tmp_path):
    ck = tmp_path / "c.ckpt"
    compute_map(REQ, backend="process", checkpoint=ck)
    with pytest.raises(SmapError, match="another computation.*epsilon"):
        compute_map(REQ.replace(epsilon=0.06), backend="process", checkpoint=ck, resume=True)
    with pytest.raises(SmapError, match="another computation.*scenario"):
        compute_map(MapRequest.from_scenario("spatial6"), backend="process", checkpoint=ck, resume=True)
    ident = REQ.prepare().identity()
    for key, value in (("software_version", "0.0.0-other"), ("robot_digest", "0" * 64)):
        with pytest.raises(SmapError, match=f"another computation \\({key}"):
            Checkpoint.open(ck, {**ident, key: value})
    # the CLI says it in one line, exit status 2
    proc = _smap("compute", "spatial6-small", "--epsilon", "0.06", "--resume", "--checkpoint", str(ck), "-q", "-o", str(tmp_path / "x.h5"), cwd=tmp_path)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and err.startswith("smap: error: checkpoint") and len(err.strip().splitlines()) == 1


def test_resume_of_a_finished_checkpoint_recomputes_nothing(tmp_path, reference):
    ck = tmp_path / "c.ckpt"
    compute_map(REQ, backend="process", checkpoint=ck)
    again = compute_map(REQ, backend="process", checkpoint=ck, resume=True)
    assert_same_map(again, reference)
    assert again.stats["resumed_tasks"] == REQ.prepare().problem.n_tasks


def test_crashed_worker_is_replaced(tmp_path, monkeypatch, reference):
    flag = tmp_path / "crashed"
    monkeypatch.setenv("SMAP_FAULT_CRASH_TASK", f"3:{flag}")
    with pytest.warns(RuntimeWarning, match="worker process died"):
        smap = compute_map(REQ, backend="pool:2", checkpoint=tmp_path / "c.ckpt")
    assert flag.exists(), "the fault was not injected"
    assert_same_map(smap, reference)


def test_a_worker_dying_while_the_main_process_is_busy_is_replaced(tmp_path, monkeypatch, reference):
    """The pool breaks while this process handles a result (a slow ``on_boxes``): the next
    submit meets the broken pool before any lost job is returned, and must restart it too."""
    monkeypatch.setenv("SMAP_FAULT_CRASH_TASK", f"3:{tmp_path / 'crashed'}")
    with pytest.warns(RuntimeWarning, match="worker process died"):
        smap = compute_map(REQ, backend="pool:2", on_boxes=lambda boxes: time.sleep(0.3))
    assert (tmp_path / "crashed").exists(), "the fault was not injected"
    assert_same_map(smap, reference)


def test_drive_restarts_a_backend_that_refuses_a_submit():
    """``schedule.drive``: a lost worker reported by ``submit`` (not only by ``result``) puts
    the job back and restarts the backend; the results are those of an undisturbed run."""
    from smap_core.engine.schedule import Frontier, LocalBackend, drive
    from smap_core.engine.search import make_evaluator

    problem = REQ.prepare().problem

    class Lost(Exception):
        pass

    class Flaky(LocalBackend):
        lost = (Lost,)
        restarts = 0
        submits = 0

        def submit(self, job):
            self.submits += 1
            if self.submits == 3:
                raise Lost
            return super().submit(job)

        def restart(self):
            self.restarts += 1

    def run(backend):
        out = {}
        drive(Frontier(problem, list(range(problem.n_tasks))), backend, on_unit=lambda r: None,
              on_task=lambda r: out.setdefault(r.task, r), tick=lambda: None)
        return out

    ev = make_evaluator(problem)
    flaky = Flaky(problem, ev)
    got, ref = run(flaky), run(LocalBackend(problem, ev))
    assert flaky.restarts == 1 and sorted(got) == sorted(ref) == list(range(problem.n_tasks))
    for t in ref:
        np.testing.assert_array_equal(got[t].lower, ref[t].lower)
        np.testing.assert_array_equal(got[t].status, ref[t].status)


def test_full_disk_keeps_the_previous_checkpoint(tmp_path, monkeypatch, reference):
    import smap_core.engine.checkpoint as ckmod

    ck = tmp_path / "c.ckpt"
    calls = {"n": 0}
    real = ckmod._atomic_h5

    def flaky(path, write):
        calls["n"] += 1
        if calls["n"] == 3:  # problem.h5, part 0, then the disk is full in the middle of part 1

            def partial(f):
                f.create_dataset("tasks", data=np.arange(3))
                raise OSError(28, "No space left on device")

            return real(path, partial)
        return real(path, write)

    monkeypatch.setattr(ckmod, "_atomic_h5", flaky)
    with pytest.warns(RuntimeWarning, match="previous checkpoint is intact"):
        smap = compute_map(REQ, backend="process", checkpoint=ck, checkpoint_every=0.0)
    assert not list(ck.glob(".*.tmp")), "the failed write left a temporary file"
    assert_same_map(smap, reference)
    monkeypatch.setattr(ckmod, "_atomic_h5", real)
    prepared = REQ.prepare()
    problem = prepared.problem
    reopened = Checkpoint.open(ck, prepared.identity())
    assert sorted(reopened.completed) == list(range(problem.n_tasks))
