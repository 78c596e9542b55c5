"""The explorer's logic without a browser (app/logic/: slicing, configuration, pose, readout,
slice state, worker, maps; app/jobs/compute_job.py, app/__main__.py)."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

import smap_core
from smap_core.errors import SmapError
from smap_core.maps.smap import SMap, synthetic_map

from smap_core.cli.common import parse_vector
from smap_core.maps.palette import STATUS_RGB

from smap_core.engine.request import MapRequest
from app.jobs.compute_job import ComputeJob, wait_until
from app.logic.configuration import joint_bounds, start_configuration
from app.logic.maps import DATA_DIR, MapEntry, check_compatible, default_map_path
from app.logic.pose import BasePose, integrate_base, pose_matrix
from app.logic.readout import readout
from app.logic.slice_state import SliceState, default_axes, set_axis
from app.logic.slicing import SliceIndex, ViewFrame, nice_ticks, slice_coords, slice_geometry
from app.logic.worker import LatestWorker


@pytest.fixture(scope="module")
def synth() -> SMap:
    return synthetic_map(5, epsilon=0.08, initial_splits=5, seed=3)


@pytest.fixture(scope="module")
def planar3():
    return smap_core.load_robot("planar3")


# --------------------------------------------------------------------------- slicing


@pytest.mark.parametrize("block", [1, 7, 256, 100_000])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_slice_index_matches_brute_force(synth: SMap, block: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    index = SliceIndex.build(synth.lower, synth.upper, block=block)
    for _ in range(5):
        coords = rng.choice(5, size=rng.integers(0, 4), replace=False)
        values = rng.uniform(0, 1, len(coords))
        h = float(rng.choice([0.0, 0.01, 0.03, 0.2]))
        got = index.query(coords, values, h)
        want = np.flatnonzero(synth.slice_mask(dict(zip(coords.tolist(), values.tolist())), h))
        np.testing.assert_array_equal(got, want)


def test_slice_index_empty_and_outside() -> None:
    lo = np.zeros((0, 3))
    index = SliceIndex.build(lo, lo)
    assert index.query([0], [0.5], 0.1).shape == (0,)
    m = synthetic_map(3, epsilon=0.1, initial_splits=3)
    index = SliceIndex.build(m.lower, m.upper)
    assert index.query([0], [5.0], 0.01).shape == (0,)
    assert len(index.query([], [], 0.0)) == len(m)


def test_slice_geometry_merges_equal_projections() -> None:
    # two boxes differing only in the non-axis coordinate project onto one box
    lower = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.5], [0.5, 0.5, 0.5, 0.0]])
    upper = np.array([[0.5, 0.5, 0.5, 0.5], [0.5, 0.5, 0.5, 1.0], [1.0, 1.0, 1.0, 0.5]])
    status = np.array([0, 2, 1], dtype=np.uint8)
    frame = ViewFrame.of(np.zeros(4), np.ones(4), (0, 1, 2), size=2.0)
    geo = slice_geometry(lower, upper, status, np.arange(3), frame)
    assert len(geo) == 2 and geo.total == 3
    order = np.argsort(geo.centres[:, 0])
    np.testing.assert_allclose(geo.centres[order], [[0.5, 0.5, 0.5], [1.5, 1.5, 1.5]])
    np.testing.assert_allclose(geo.sizes, 1.0)
    np.testing.assert_array_equal(geo.status[order], [2, 1])  # strongest status kept
    np.testing.assert_array_equal(geo.colors[order], STATUS_RGB[[2, 1]])
    np.testing.assert_array_equal(geo.counts(), [0, 1, 1])


def test_view_frame_maps_search_range_to_cube() -> None:
    frame = ViewFrame.of(np.array([-1.0, 0.0, 2.0, 5.0]), np.array([1.0, 0.5, 2.0, 6.0]), (3, 0, 2), size=1.5)
    np.testing.assert_allclose(frame.point(np.array([-1.0, 0.3, 2.0, 5.0])), [0.0, 0.0, 0.75])
    np.testing.assert_allclose(frame.point(np.array([[1.0, 0.3, 2.5, 6.0]])), [[1.5, 1.5, 1.5]])


def test_nice_ticks_are_round_and_inside() -> None:
    t = nice_ticks(-0.4189, -0.3142)
    assert len(t) >= 3 and t[0] >= -0.4189 and t[-1] <= -0.3142
    step = np.diff(t)
    assert np.allclose(step, 0.025) and np.allclose(np.round(t / 0.025) * 0.025, t)
    assert np.signbit(nice_ticks(0.0, 0.7854)).sum() == 0  # no "-0" label
    assert nice_ticks(1.0, 1.0).tolist() == [1.0]


def test_slice_coords_and_state() -> None:
    searched = np.array([True, True, True, True, True, False])
    assert slice_coords(searched, (0, 2, 4)).tolist() == [1, 3]
    st = SliceState((0, 2, 4), np.zeros(6), half_thickness=0.03)
    assert st.contains(np.array([9.0, 0.02, 9.0, -0.03, 9.0, 9.0]), searched)
    assert not st.contains(np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.0]), searched)
    assert set_axis((0, 1, 2), 0, 2) == (2, 1, 0)
    assert set_axis((0, 1, 2), 1, 4) == (0, 4, 2)


def test_default_axes_prefers_searched() -> None:
    smap = SimpleNamespace(searched=np.array([False, True, True, False, True, True]))
    assert default_axes(smap, 6) == (1, 2, 4)
    assert default_axes(SimpleNamespace(searched=np.array([True, True])), 2) == (0, 1, 1)


# --------------------------------------------------------------------------- joints and readouts


def test_joint_bounds_intersect_limits_and_region() -> None:
    robot = SimpleNamespace(lower=np.array([-1.0, -1.0, -1.0]), upper=np.array([1.0, 1.0, 1.0]))
    smap = SimpleNamespace(search_lower=np.array([-2.0, 0.2, 0.0]), search_upper=np.array([0.5, 0.4, 3.0]),
                           searched=np.array([True, True, False]))
    lo, hi = joint_bounds(robot, smap)
    np.testing.assert_allclose(lo, [-1.0, 0.2, -1.0])
    np.testing.assert_allclose(hi, [0.5, 0.4, 1.0])


def test_start_configuration_lies_outside_the_map(synth: SMap) -> None:
    robot = SimpleNamespace(lower=np.zeros(5), upper=np.ones(5))
    q = start_configuration(robot, synth, margin=0.05)
    assert q.shape == (5,)
    assert float(synth.distance(q)) >= 0.05
    assert np.all(q >= 0) and np.all(q <= 1)


def test_shipped_maps_open_and_read_out() -> None:
    path = default_map_path()
    assert path.parent == DATA_DIR and path.is_file(), "data/spatial6.h5 or data/planar3.h5 must be shipped"
    for name in ("spatial6.h5", "planar3.h5"):
        if not (DATA_DIR / name).is_file():
            continue
        smap = smap_core.maps.smap.load_map(DATA_DIR / name)
        robot = smap_core.load_robot(smap.robot)
        entry = MapEntry.open(DATA_DIR / name, robot)
        q = start_configuration(robot, smap)
        r = readout(entry.smap, robot, q)
        assert r.distance_exact > 0 and not r.inside
        assert r.distance_sphere <= r.distance_exact + 1e-12  # spheres enclose the boxes
        assert np.isclose(r.manipulability, abs(r.det))
        assert 0 <= r.nearest < len(smap)
        assert "distance (exact)" in r.markdown()


# --------------------------------------------------------------------------- free floating


def test_integrate_base_no_motion_and_reversal(planar3) -> None:
    q0 = np.array([0.1, -0.8, 0.3])
    q1 = np.array([0.6, -0.2, -0.2])
    pose = BasePose()
    assert np.allclose(integrate_base(planar3, q0, q0, pose).position, 0.0)
    there = integrate_base(planar3, q0, q1, pose)
    assert np.linalg.norm(there.position) > 1e-4  # the base moves
    assert np.isclose(np.linalg.norm(there.wxyz), 1.0)
    back = integrate_base(planar3, q1, q0, there)  # the same straight path backwards undoes it
    np.testing.assert_allclose(pose_matrix(back), np.eye(4), atol=1e-5)


def test_integrate_base_is_path_dependent(planar3) -> None:
    q0, qa, qb = np.array([0.0, -0.8, 0.3]), np.array([0.8, -0.8, 0.3]), np.array([0.8, 0.0, 0.3])
    pose = BasePose()
    for a, b in ((q0, qa), (qa, qb), (qb, q0)):  # a closed loop in joint space
        pose = integrate_base(planar3, a, b, pose)
    rot = pose_matrix(pose)[:3, :3]
    assert np.degrees(np.arccos(np.clip((np.trace(rot) - 1) / 2, -1, 1))) > 0.05  # net rotation
    # planar robot: the base stays in its x-z plane and turns about y
    assert abs(pose.position[1]) < 1e-9 and abs(pose.wxyz[1]) < 1e-9 and abs(pose.wxyz[3]) < 1e-9


def test_integrate_base_converges_with_step(planar3) -> None:
    q0, q1 = np.array([0.0, -1.0, 0.2]), np.array([1.0, 0.2, -0.5])
    coarse = integrate_base(planar3, q0, q1, BasePose(), max_step=0.05)
    fine = integrate_base(planar3, q0, q1, BasePose(), max_step=0.002)
    np.testing.assert_allclose(coarse.position, fine.position, atol=1e-4)


# --------------------------------------------------------------------------- helpers


def test_parse_vector() -> None:
    """The panels' text boxes go through the library's parse, with the count they need."""
    np.testing.assert_allclose(parse_vector("1, 2 3", "goal", 3), [1, 2, 3])
    with pytest.raises(ValueError, match="goal must be numbers"):
        parse_vector("1, x, 3", "goal", 3)
    with pytest.raises(ValueError, match="goal needs 3 values, got 2"):
        parse_vector("1, 2", "goal", 3)
    with pytest.raises(ValueError, match="goal contains NaN or infinite"):
        parse_vector("1, 2, nan", "goal", 3)


def test_latest_worker_runs_only_the_latest() -> None:
    ran: list[int] = []
    gate = threading.Event()
    errors: list[BaseException] = []
    w = LatestWorker(on_error=errors.append)
    w.submit("a", lambda: (gate.wait(5), ran.append(-1)))
    time.sleep(0.05)
    for k in range(50):
        w.submit("a", lambda k=k: ran.append(k))
    w.submit("b", lambda: 1 / 0)
    gate.set()
    assert w.idle(5)
    assert ran == [-1, 49]
    assert len(errors) == 1 and isinstance(errors[0], ZeroDivisionError)
    w.submit("a", lambda: ran.append(100))  # still alive after an error
    assert w.idle(5) and ran[-1] == 100
    w.stop()


def test_delayed_jobs_run_the_latest_per_key_after_its_delay() -> None:
    from app.logic.worker import DelayedJobs

    ran: list[tuple[str, float]] = []
    errors: list[BaseException] = []
    d = DelayedJobs(on_error=errors.append)
    t0 = time.monotonic()
    for k in range(20):  # a drag: each move replaces the waiting job
        d.schedule("a", 0.2, lambda k=k: ran.append((f"a{k}", time.monotonic() - t0)))
    d.schedule("b", 0.05, lambda: ran.append(("b", time.monotonic() - t0)))
    d.schedule("c", 0.1, lambda: 1 / 0)
    d.schedule("e", 0.1, lambda: ran.append(("e", 0.0)))
    d.cancel("e")
    deadline = time.monotonic() + 5
    while len(ran) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.3)
    assert [name for name, _ in ran] == ["b", "a19"]  # by deadline; only the latest "a"; "e" cancelled
    assert ran[0][1] >= 0.05 and ran[1][1] >= 0.2
    assert len(errors) == 1 and isinstance(errors[0], ZeroDivisionError)
    assert not d.waiting("a")
    d.stop()
    d.schedule("f", 0.0, lambda: ran.append(("f", 0.0)))  # stopped: nothing more runs
    time.sleep(0.1)
    assert ran[-1][0] == "a19"


# --------------------------------------------------------------------------- maps and entry point


def test_map_entry_refuses_bad_files(tmp_path, planar3) -> None:
    with pytest.raises(SmapError, match="does not exist"):
        MapEntry.open(tmp_path / "missing.h5", planar3)
    junk = tmp_path / "junk.h5"
    junk.write_text("not a map")
    with pytest.raises(SmapError, match="not an HDF5 file"):
        MapEntry.open(junk, planar3)
    spatial = smap_core.load_robot("spatial6")
    smap = synthetic_map(3, joints=planar3.joint_names)
    smap.robot_digest = planar3.digest
    check_compatible(smap, planar3)
    with pytest.raises(SmapError, match="another robot"):
        check_compatible(smap, spatial)


def test_map_entry_background_index(synth: SMap) -> None:
    entry = MapEntry.from_smap(synth, "synthetic", background=True)
    assert entry.wait_ready(30) and entry.ready
    assert entry.index_seconds >= 0 and len(entry.index) == len(synth)


def test_main_bad_map_exits_2(tmp_path, capsys) -> None:
    from app.__main__ import main

    assert main(["--map", str(tmp_path / "nope.h5"), "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("smap-explorer: error:") and "does not exist" in err[0]


def test_main_digest_mismatch_exits_2(capsys) -> None:
    from app.__main__ import main

    path = DATA_DIR / "planar3.h5"
    if not path.is_file():
        pytest.skip("data/planar3.h5 not shipped")
    assert main(["--map", str(path), "--robot", "spatial6", "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "another robot" in err[0]


# --------------------------------------------------------------------------- background computation


def test_compute_job_finishes_and_loads(planar3) -> None:
    events: dict[str, object] = {"progress": 0}

    def progress(p):
        events["progress"] = int(events["progress"]) + 1
        events["text"] = p.text()

    done = threading.Event()
    job = ComputeJob(MapRequest(robot="planar3", lower=[-0.5, -0.5, -0.3], upper=[0.5, 0.5, 0.3], epsilon=0.1,
                                initial_splits=2, search_last=True), "process",
                     on_progress=progress, on_done=lambda p: (events.update(path=p), done.set()),
                     on_error=lambda m: (events.update(error=m), done.set()))
    assert done.wait(90), "the computation did not finish"
    assert "error" not in events, events.get("error")
    path = events["path"]
    entry = MapEntry.open(path, planar3)
    assert len(entry.smap) > 0 and events["progress"] >= 1 and "certified" in events["text"]
    path.unlink()


def test_compute_job_cancel_stops_the_process() -> None:
    import os

    cancelled = threading.Event()
    job = ComputeJob(MapRequest(robot="spatial6", epsilon=0.001, initial_splits=12), "pool:2",
                     on_progress=lambda p: None, on_done=lambda p: None, on_error=lambda m: None,
                     on_cancel=cancelled.set)
    pid = job.pid
    assert pid is not None
    wait_until(lambda: len(_children(pid)) >= 2, 20)  # the engine's worker pool is up
    workers = _children(pid)
    t0 = time.perf_counter()
    job.cancel()
    assert time.perf_counter() - t0 < 5
    assert cancelled.wait(5)
    assert not job.running
    assert wait_until(lambda: not _alive(pid), 5)
    assert wait_until(lambda: not any(_alive(w) for w in workers), 10), "the engine's workers outlived the cancel"


def _children(pid: int) -> list[int]:
    import os

    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry))
    return out


def _alive(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie awaiting its parent's wait counts as gone
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
