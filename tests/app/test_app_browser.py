"""End-to-end tests of the explorer in headless Chromium (playwright + Debian's chromium).

The server runs in this process on a free port (``port=0``) with the shipped
data/spatial6.h5 (58k boxes; a slice shows a few hundred, which software WebGL draws
at interactive rates).  One page serves most tests (loading the viewer is the slow part
on a loaded machine); a second page checks per-client state and disconnects.
scripts/test.sh installs chromium; without it these tests fail with the command that
installs it.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from app.logic.maps import DATA_DIR
from app.logic.configuration import joint_bounds
from helpers.browser import (canvas_variance, drag_gizmo, fill_input, open_page, open_pages, readout_text,
                         set_number, wait_for)

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]


@pytest.fixture(scope="module")
def explorer():
    from app.logic.maps import prepare
    from app.server import Explorer

    entry, robot = prepare(str(DATA_DIR / "spatial6.h5"), None)
    ex = Explorer(entry, robot, host="127.0.0.1", port=0)
    yield ex
    ex.stop()


@pytest.fixture(scope="module")
def main_page(explorer, browser):
    page, session = open_page(browser, explorer, width=1280, height=760)
    yield page, session
    page.close()


def test_page_shows_robot_and_map(main_page, tmp_path) -> None:
    page, s = main_page
    # scene nodes of this client: the arm's meshes, the spacecraft, the slice as one batched mesh
    assert len(s.robot_view.urdf._meshes) >= 8
    assert s.robot_view.box is not None and s.map_view._mesh is not None
    assert len(s.map_view.geometry) > 0 and s.map_view.drawing == "cubes"
    assert s.map_view.last_seconds < 0.1
    wait_for(lambda: canvas_variance(page) > 50.0, 30, what="a non-blank canvas")
    page.screenshot(path=str(tmp_path / "main.png"))
    assert readout_text(page).endswith("rad")


def test_joint_slider_moves_readout_and_marker(main_page) -> None:
    page, s = main_page
    before = readout_text(page)
    q_before = s.q.copy()
    marker_before = np.array(s.map_view.marker.position)
    lo, hi = joint_bounds(s.robot, s.entry.smap)
    target = float(q_before[2] + 0.3 * (lo[2] - q_before[2]))  # panda_joint4, a map axis, towards the sheet
    set_number(page, 2, target)
    wait_for(lambda: readout_text(page) != before, 30, what="the distance readout to change")
    s.worker.idle(10)
    assert abs(s.q[2] - target) < 1e-5 and np.allclose(np.delete(s.q, 2), np.delete(q_before, 2))
    assert not np.allclose(np.array(s.map_view.marker.position), marker_before)
    # drag with the keyboard too: the slider itself sends updates
    slider = page.get_by_role("slider").nth(2)
    slider.focus()
    q_mid = s.q.copy()
    for _ in range(3):
        slider.press("ArrowRight")
    wait_for(lambda: s.q[2] > q_mid[2] + 0.0015, 30, what="the slider to move the joint")
    s.worker.idle(10)
    times = list(s.timings["pose"])
    assert len(times) >= 2  # each slider update re-posed the robot and the readout (rates: benchmarks/bench_explorer.py)


def test_planner_runs_and_shows_steps(main_page, tmp_path) -> None:
    page, s = main_page
    page.get_by_role("tab", name="Planner").click()
    page.get_by_role("button", name="Run planner").click()
    wait_for(lambda: s.planner.result is not None, 60, what="the planner result")
    wait_for(lambda: "steps" in page.locator("body").inner_text(), 30, what="the planner summary in the page")
    res = s.planner.result
    assert len(res.iterates) >= 2 and np.all(res.distances >= 0.03 - 1e-9)
    wait_for(lambda: "steps" in s.map_view._plan_nodes, 10, what="the plan polyline")
    assert page.locator(".uplot").count() >= 2
    # playback: a step moves the configuration to that iterate
    s.planner.show_step(len(res.iterates) - 1)
    s.worker.idle(10)
    assert np.allclose(s.q, np.clip(res.iterates[-1], *joint_bounds(s.robot, s.entry.smap)))
    wait_for(lambda: canvas_variance(page) > 50.0, 30, what="a non-blank canvas")
    page.screenshot(path=str(tmp_path / "planner.png"))


def test_tabs_are_independent_and_disconnect_cancels_compute(explorer, browser, main_page) -> None:
    page1, s1 = main_page
    # a second viewer on a loaded machine: its page takes long to load and render (120 s, as
    # open_pages allows; the default 30 s of a browser action was the flaky part)
    page2, s2 = open_page(browser, explorer, width=1000, height=650, timeout=120)
    try:
        q1 = s1.q.copy()
        hi = joint_bounds(s2.robot, s2.entry.smap)[1]
        target = float(s2.q[0] + 0.05 if s2.q[0] + 0.05 <= hi[0] else s2.q[0] - 0.05)
        set_number(page2, 0, target)
        # tab 2's joint reached the typed value (not merely differs from tab 1's, which earlier tests moved)
        wait_for(lambda: abs(s2.q[0] - target) < 1e-5, 60, what="tab 2's joint to move")
        s2.worker.idle(30)
        assert np.array_equal(s1.q, q1)  # the first tab did not move
        # start a long computation in tab 2, then close the tab mid-computation
        page2.get_by_role("tab", name="Compute").click()
        page2.get_by_role("button", name="Start computation").click()
        job = wait_for(lambda: s2.compute.job, 30, what="the computation to start")
        pid = job.pid
        page2.close()
        wait_for(lambda: s2.closed, 30, what="the server to notice the disconnect")
        wait_for(lambda: not job.running, 30, what="the computation to be cancelled")
        assert not _alive(pid)
        # the server still serves the first tab
        page1.get_by_role("tab", name="Explore").click()
        before = readout_text(page1)
        set_number(page1, 2, float(s1.q[2] + 0.01))
        wait_for(lambda: readout_text(page1) != before, 30, what="tab 1's readout to change")
        assert not explorer.errors
    finally:
        if not page2.is_closed():
            page2.close()


def test_compute_small_map_in_background(main_page) -> None:
    page, s = main_page
    page.get_by_role("tab", name="Compute").click()
    fill_input(page, s.compute.lower.value, "0.2, -1.1, -0.4189, 0.0, 0.6, 0.0")
    fill_input(page, s.compute.upper.value, "0.4, -0.9, -0.36, 0.1571, 0.9, 0.0")
    wait_for(lambda: s.compute.lower.value.startswith("0.2") and s.compute.upper.value.startswith("0.4"), 10,
             what="the typed region")
    old = s.entry
    page.get_by_role("button", name="Start computation").click()
    wait_for(lambda: s.entry is not old, 150, what="the computed map to be loaded")
    s.worker.idle(20)
    assert len(s.entry.smap) > 0 and s.entry.path is None
    assert np.isclose(s.entry.smap.search_lower[0], 0.2) and np.isclose(s.entry.smap.search_upper[0], 0.4)
    wait_for(lambda: "done" in page.locator("body").inner_text(), 30, what="the 'done' status")
    assert s.map_view.geometry is not None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _gizmo_row(page, row: str) -> str:
    return readout_text(page, row)


def test_gizmo_drag_moves_joints_and_readout(main_page) -> None:
    page, s = main_page
    page.get_by_role("tab", name="Explore").click()
    s.gizmo.snap()
    s.worker.idle(10)
    q0 = s.q.copy()
    before = _gizmo_row(page, "error to the gizmo")
    pos, wxyz = np.array(s.gizmo.handle.position), np.array(s.gizmo.handle.wxyz)
    drag_gizmo(s, pos + np.array([0.0, 0.04, 0.02]), wxyz)  # the message a drag sends, through viser's dispatch
    wait_for(lambda: not np.allclose(s.q, q0), 20, what="the gizmo to move the joints")
    wait_for(lambda: not s.gizmo.chasing, 60, what="the chase to end")
    s.worker.idle(10)
    assert s.gizmo.stats.steps > 0 and s.gizmo.stats.kind == "fixed"  # free-floating off: J_m
    assert np.allclose([sl.value for sl in s.joint_sliders], s.q)  # the sliders follow
    wait_for(lambda: _gizmo_row(page, "error to the gizmo") != before, 30, what="the gizmo readout in the page")
    assert "mm" in _gizmo_row(page, "error to the gizmo")
    amp = float(_gizmo_row(page, "amplification ||qdot|| / ||nu||").strip("`"))
    assert np.isclose(amp, s.gizmo.stats.amplification, rtol=0.01, atol=0.01) and amp > 0
    assert _gizmo_row(page, "det J*").strip("`") == f"{s.last_readout.det:+.4e}"
    # free-floating: J*, and the spacecraft moves
    page.get_by_text("Free-floating", exact=True).click()
    wait_for(lambda: s.floating, 10, what="free-floating on")
    q1, base1 = s.q.copy(), s.base.copy()
    drag_gizmo(s, np.array(s.gizmo.handle.position) + np.array([0.03, 0.0, 0.0]), wxyz)
    wait_for(lambda: not np.allclose(s.q, q1), 20, what="the free-floating drag")
    wait_for(lambda: not s.gizmo.chasing, 60, what="the chase to end")
    s.worker.idle(10)
    assert s.gizmo.stats.kind == "generalized" and not np.allclose(s.base.position, base1.position)
    wait_for(lambda: "J* (free-floating" in _gizmo_row(page, "Jacobian in use"), 20, what="J* in the page")
    page.get_by_text("Free-floating", exact=True).click()
    wait_for(lambda: not s.floating, 10, what="free-floating off")


def test_gizmo_keep_clear_slides_along_the_map(explorer, main_page) -> None:
    page, s = main_page
    if s.entry.path is None or s.entry.path.name != "spatial6.h5":
        s.set_map(explorer.open_map(DATA_DIR / "spatial6.h5"))
        s.worker.idle(20)
    smap = s.entry.smap
    lo, hi = joint_bounds(s.robot, smap)
    pts = lo + (hi - lo) * np.random.default_rng(3).random((2000, s.robot.n))
    c = smap.certified_clearance(pts)
    ok = np.flatnonzero((np.asarray(c.bound) == "map") & (c.value > 0.03) & (c.value < 0.08))
    s.set_q(pts[ok[0]])  # near the map, bounded by it
    s.worker.idle(10)
    s.gizmo.snap()
    delta = 0.01
    h = smap.clearance_and_gradient(s.q)[1]
    s.gizmo.keep_clear.value = True
    s.gizmo.delta.value = delta
    s.floating = False
    try:
        # drag the gizmo where the end effector would be deep inside the map: q - 0.3 h
        p_in, R_in = s.robot.end_effector_pose(np.clip(s.q - 0.3 * h, lo, hi))
        from app.logic.pose import pose_from_matrix

        t = np.eye(4)
        t[:3, :3], t[:3, 3] = R_in, p_in
        drag_gizmo(s, *pose_from_matrix(t))
        wait_for(lambda: s.gizmo.stats.steps > 0, 20, what="the chase to start")
        wait_for(lambda: not s.gizmo.chasing, 60, what="the chase to end")
        s.worker.idle(10)
        assert float(smap.clearance(s.q)) >= delta - 1e-9 and not s.last_readout.inside
        assert s.gizmo.stats.slides > 0  # it did meet the map and was held off
    finally:
        s.gizmo.keep_clear.value = False


@pytest.mark.timeout(600)  # three software-WebGL pages on two shared cores
def test_three_pages_each_show_their_own_readout(explorer, browser, main_page) -> None:
    """Three pages at once, each with its own configuration and readout (three rather than
    five: each page costs about 40 s of software WebGL on two cores; five scripted clients
    are tested without a browser in test_scripted_clients.py)."""
    page1, s1 = main_page
    pages = [main_page] + open_pages(browser, explorer, 2)
    try:
        lo, hi = joint_bounds(s1.robot, s1.entry.smap)
        for k, (page, s) in enumerate(pages):
            page.get_by_role("tab", name="Explore").click()
            set_number(page, 2, float(lo[2] + (0.15 + 0.3 * k) * (hi[2] - lo[2])))
        for k, (page, s) in enumerate(pages):
            target = float(lo[2] + (0.15 + 0.3 * k) * (hi[2] - lo[2]))
            wait_for(lambda: abs(s.q[2] - target) < 1e-5, 60, what=f"page {k}'s joint")
            s.worker.idle(10)
            wait_for(lambda: readout_text(page, "det J*").strip("`") == f"{s.last_readout.det:+.4e}", 60,
                     what=f"page {k}'s own readout")
        dets = {readout_text(page, "det J*") for page, _ in pages}
        assert len(dets) == 3  # three configurations, three readouts
        assert len({id(s) for _, s in pages}) == 3 and not explorer.errors
    finally:
        for page, _ in pages[1:]:
            page.close()


def test_map_list_opens_maps_and_screenshot(main_page, tmp_path, monkeypatch) -> None:
    page, s = main_page
    monkeypatch.setenv("SMAP_SCREENSHOT_DIR", str(tmp_path / "shots"))
    if not s.computed:  # run alone: no map was computed in this session by the test above
        from app.logic.maps import MapEntry

        s.computed.append(MapEntry.from_smap(s.entry.smap, "computed", background=False))
    page.get_by_role("tab", name="Map").click()
    labels = list(s.map_file.list.options())
    assert "shipped: spatial6.h5" in labels and "shipped: planar3.h5" in labels
    assert any(label.startswith("computed #1") for label in labels)  # the map computed in this session
    page.get_by_role("button", name="Screenshot").click()
    wait_for(lambda: s.map_file.last_screenshot is not None, 60, what="the screenshot")
    shot = s.map_file.last_screenshot
    assert shot.parent == tmp_path / "shots" and shot.is_file()
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB"), dtype=np.float64)
    assert img.shape[0] > 100 and img.var() > 50.0
    wait_for(lambda: str(shot) in page.locator("body").inner_text(), 20, what="the screenshot's path in the page")
    # open the shipped spatial6 map from the list, then the computed one again
    s.map_file.list.dropdown.value = "shipped: spatial6.h5"
    page.get_by_role("button", name="Open selected").click()
    wait_for(lambda: s.entry.path is not None and s.entry.path.name == "spatial6.h5", 30, what="spatial6 opened")
    s.worker.idle(30)  # the opening's job ends by setting the list to spatial6: not after the value below
    computed = next(label for label in s.map_file.list.options() if label.startswith("computed #1"))
    s.map_file.list.dropdown.value = computed
    page.get_by_role("button", name="Open selected").click()
    wait_for(lambda: s.entry.path is None, 30, what="the computed map reopened")
    # planar3 is for another robot: refused, the map stays
    s.map_file.list.dropdown.value = "shipped: planar3.h5"
    page.get_by_role("button", name="Open selected").click()
    s.worker.idle(20)
    assert s.entry.path is None and not s.worker_errors
