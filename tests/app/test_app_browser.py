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

from app.maps import DATA_DIR
from app.state import joint_bounds
from app.testing import canvas_variance, chromium_path, fill_input, open_page, readout_text, set_number, wait_for

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]


@pytest.fixture(scope="module")
def explorer():
    from app.__main__ import prepare
    from app.server import Explorer

    entry, robot = prepare(str(DATA_DIR / "spatial6.h5"), None)
    ex = Explorer(entry, robot, host="127.0.0.1", port=0)
    yield ex
    ex.stop()


@pytest.fixture(scope="module")
def browser():
    path = chromium_path()
    if path is None:
        pytest.fail("the browser tests need Debian's chromium: apt-get install -y chromium (scripts/test.sh does it)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=path, headless=True)
        yield b
        b.close()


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
    assert len(times) >= 2  # each slider update re-posed the robot and the readout (rates: app.bench)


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
    page2, s2 = open_page(browser, explorer, width=1000, height=650)
    try:
        q1 = s1.q.copy()
        set_number(page2, 0, float(s2.q[0] + 0.05))
        wait_for(lambda: s2.q[0] > q1[0] + 0.01 or s2.q[0] != s1.q[0], 30, what="tab 2's joint to move")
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
