"""The Dask backend: a LocalCluster of 2 worker processes, and a scheduler with two workers
started as separate processes by Dask's own command-line tools, give the process pool's
map, box for box; a scheduler that does not answer fails fast with its address."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("distributed")

from smap_core.engine.compute import compute_map  # noqa: E402
from smap_core.engine.request import MapRequest  # noqa: E402
from smap_core.errors import SmapError  # noqa: E402

REQ = MapRequest.from_scenario("spatial6-small", epsilon=0.05)


@pytest.mark.timeout(120)
def test_local_cluster_gives_the_same_map(tmp_path):
    pool = compute_map(REQ, backend="process")
    dask = compute_map(REQ, backend="dask:2", checkpoint=tmp_path / "c.ckpt")
    np.testing.assert_array_equal(dask.lower, pool.lower)
    np.testing.assert_array_equal(dask.upper, pool.upper)
    np.testing.assert_array_equal(dask.status, pool.status)
    assert dask.stats["boxes_evaluated"] == pool.stats["boxes_evaluated"]


@pytest.mark.timeout(120)
def test_tasks_proven_in_two_parts_on_dask_give_the_same_map(monkeypatch):
    """Every task's proofs in two finish jobs (``schedule.FINISH_SPLIT_BOXES`` 1): each part
    is its own Dask task (its own key), so both shares come back."""
    from smap_core.engine import schedule

    monkeypatch.setattr(schedule, "FINISH_SPLIT_BOXES", 1)
    pool = compute_map(REQ, backend="process")
    assert (pool.status == 2).sum() > 10
    dask = compute_map(REQ, backend="dask:2")
    np.testing.assert_array_equal(dask.lower, pool.lower)
    np.testing.assert_array_equal(dask.status, pool.status)


def test_unreachable_scheduler_fails_fast():
    t0 = time.monotonic()
    with pytest.raises(SmapError, match="tcp://127.0.0.1:9"):
        compute_map(REQ, backend="tcp://127.0.0.1:9")
    assert time.monotonic() - t0 < 30


def test_scheduler_and_local_are_exclusive():
    from smap_core.engine.backend import Backend

    with pytest.raises(SmapError, match="not both"):
        Backend("dask", workers=2, address="tcp://127.0.0.1:9")
    with pytest.raises(SmapError, match="not both"), pytest.warns(DeprecationWarning):
        compute_map("spatial6-small", epsilon=0.05, scheduler="tcp://127.0.0.1:9", dask_local=2)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(300)
def test_scheduler_and_workers_as_separate_processes_give_the_same_map(tmp_path):
    """The cluster shape of docs/distributed.md: ``dask scheduler`` and two ``dask worker``
    processes started from the command line (loopback only), then ``--scheduler``."""
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    from distributed import Client

    dask_cli = Path(sys.executable).with_name("dask")
    if not dask_cli.exists():
        pytest.skip("the dask command-line tool is not installed beside this Python")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[2]), os.environ.get("PYTHONPATH", "")])}
    logs = [open(tmp_path / f"{name}.log", "w") for name in ("scheduler", "worker0", "worker1")]
    procs = [subprocess.Popen([str(dask_cli), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              env=env, stdout=logs[0], stderr=subprocess.STDOUT, start_new_session=True)]
    try:
        for i in (1, 2):
            procs.append(subprocess.Popen([str(dask_cli), "worker", address, "--nthreads", "1", "--no-dashboard", "--local-directory", str(tmp_path / f"w{i}")],
                                          env=env, stdout=logs[i], stderr=subprocess.STDOUT, start_new_session=True))
        deadline = time.monotonic() + 120
        with Client(address, timeout=120) as client:
            while len(client.scheduler_info()["workers"]) < 2:
                assert time.monotonic() < deadline, "two dask workers did not register within 120 s: " + (tmp_path / "worker0.log").read_text()[-2000:]
                time.sleep(0.2)
        pool = compute_map(REQ.replace(unit_budget=32), backend="pool:2")
        dask = compute_map(REQ.replace(unit_budget=32), backend=address, checkpoint=tmp_path / "c.ckpt")
        np.testing.assert_array_equal(dask.lower, pool.lower)
        np.testing.assert_array_equal(dask.upper, pool.upper)
        np.testing.assert_array_equal(dask.status, pool.status)
        assert dask.stats["boxes_evaluated"] == pool.stats["boxes_evaluated"]
        assert dask.stats["workers"] == 2 and dask.stats["units"] > 16
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in reversed(procs):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
        for log in logs:
            log.close()
