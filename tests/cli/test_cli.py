"""The ``smap`` command line: results on stdout, bad input as one line with exit status 2."""

from __future__ import annotations

import subprocess
import sys

import h5py
import numpy as np
import pytest


def smap(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "smap_core.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=600)


def _one_line_error(res: subprocess.CompletedProcess, match: str) -> None:
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("smap: error:"), res.stderr
    assert match in lines[0], lines[0]


def test_info_robot_prints_joints_masses_and_det():
    res = smap("info", "spatial6", "--q", "0.1,-0.5,-1.2,0.2,1.5,0.3")
    assert res.returncode == 0, res.stderr
    for name in ("panda_joint1", "panda_joint7", "det J*", "342.45"):
        assert name in res.stdout
    import smap_core

    det = smap_core.load_robot("spatial6").det_generalized_jacobian([0.1, -0.5, -1.2, 0.2, 1.5, 0.3])
    assert f"{det:.6e}" in res.stdout


@pytest.mark.parametrize(
    "args, match",
    [
        (("info", "no-such-robot"), "unknown robot"),
        (("info", "spatial6", "--q", "1,2,3"), "needs 6 values"),
        (("info", "spatial6", "--q", "1,2,3,4,5,nan"), "NaN"),
        (("info", "spatial6", "--q", "a,b"), "numbers"),
        (("compute", "no-such-scenario", "--out", "x.h5"), "unknown scenario"),
        (("compute", "spatial6-small", "--out", "missing-folder/x.h5"), "does not exist"),
        (("compute", "spatial6-small", "--epsilon", "0", "--out", "x.h5"), "epsilon"),
        (("compute", "--robot", "spatial6", "--lower", "1,0,0,0,0,0", "--upper", "0,1,1,1,1,1", "--epsilon", "0.1", "--splits", "2", "--out", "x.h5"), "inverted"),
        (("compute", "spatial6-small", "--backend", "threads", "--out", "x.h5"), "bad backend 'threads'"),
        (("compute", "spatial6-small", "--backend", "pool:0", "--out", "x.h5"), "workers must be at least 1"),
        (("compute", "spatial6-small", "--backend", "pool:2", "--workers", "2", "--out", "x.h5"), "give one of --backend, --workers"),
        (("compute", "spatial6-small", "--scheduler", "tcp://127.0.0.1:9", "--dask-local", "2", "--out", "x.h5"), "give one of"),
        (("compute", "spatial6-small", "--task-size", "0", "--out", "x.h5"), "task size must be at least 1"),
    ],
)
def test_bad_input_is_one_line_with_status_2(args, match, tmp_path):
    _one_line_error(smap(*args, cwd=tmp_path), match)
    assert not any(tmp_path.iterdir()), "nothing may be written on failure"


def test_info_refuses_a_foreign_file(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f["x"] = np.zeros(3)
    _one_line_error(smap("info", str(path)), "")


def test_compute_then_info_round_trip(tmp_path):
    out = tmp_path / "small.h5"
    res = smap("compute", "spatial6-small", "--workers", "1", "--quiet", "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert out.is_file() and "wrote" in res.stdout
    info = smap("info", str(out))
    assert info.returncode == 0 and "spatial6" in info.stdout and "proven singular" in info.stdout
    assert not list(tmp_path.glob("*.tmp"))


def test_compute_builds_the_request_and_backend_of_its_options(tmp_path):
    """``smap compute`` with ``--backend`` gives the map of ``compute_map`` on the same request."""
    from conftest import assert_same_map

    from smap_core.engine.compute import compute_map
    from smap_core.engine.request import MapRequest
    from smap_core.maps.smap import load_map

    out = tmp_path / "m.h5"
    res = smap("compute", "planar3", "--epsilon", "0.1", "--splits", "4", "--unit-budget", "64", "--backend", "process", "--quiet", "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert "on 1 worker" in res.stdout
    want = compute_map(MapRequest.from_scenario("planar3", epsilon=0.1, initial_splits=4, unit_budget=64), backend="process")
    got = load_map(out)
    assert got.stats["units"] == want.stats["units"] > 16
    assert_same_map(got, want)


def test_ctrl_c_during_compute_exits_cleanly(tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) while the pool
    works: exit status 130, a one-line message, no traceback, no map written (finished
    tasks stay in the checkpoint folder for ``--resume``). spatial6, whose search outlasts
    the interrupt on a loaded machine. The child gets SIGINT's default disposition: a test
    run started in the background of a non-interactive shell ignores SIGINT, and a child
    would inherit that (Python keeps an ignored SIGINT ignored)."""
    import os
    import signal
    import threading
    import time

    out = tmp_path / "map.h5"
    proc = subprocess.Popen([sys.executable, "-m", "smap_core.cli", "compute", "spatial6", "--workers", "2", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    chunks: list[str] = []
    reader = threading.Thread(target=lambda: chunks.extend(iter(lambda: proc.stderr.read(64), "")), daemon=True)
    reader.start()
    deadline = time.time() + 120
    while time.time() < deadline and "boxes evaluated" not in "".join(chunks) and proc.poll() is None:
        time.sleep(0.2)
    assert proc.poll() is None, "the computation ended before it could be interrupted"
    assert "boxes evaluated" in "".join(chunks)  # the pool is at work
    os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    reader.join(timeout=10)
    err = "".join(chunks)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    # no map, no partial file; only the checkpoint of finished tasks, which the message names
    assert not out.exists() and not list(tmp_path.glob("*.h5*tmp*"))
    leftovers = [p.name for p in tmp_path.iterdir()]
    assert leftovers in ([], ["map.h5.ckpt"]), leftovers
    if leftovers:
        assert "--resume" in err
