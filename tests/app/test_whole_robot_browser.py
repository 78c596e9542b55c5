"""The explorer on its default map, the whole robot's (data/spatial6-full.h5, 981,663 boxes),
in headless Chromium: the certified readout, the camera clear of the control panel, a click
on a box of the slice and a rectangle selection (Shift + drag) that sets the refine region.

Clicks are aimed with the client's own camera (``app.logic.picking.project``, the same
projection the rectangle selection uses on the server).
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from app.logic.maps import default_map_path
from app.logic.picking import project
from app.scene.map_view import VIEW_ORIGIN
from helpers.browser import open_page, readout_text, wait_for

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]


@pytest.fixture(scope="module")
def explorer():
    from app.logic.maps import prepare
    from app.server import Explorer

    entry, robot = prepare(str(default_map_path()), None)
    ex = Explorer(entry, robot, host="127.0.0.1", port=0)
    yield ex
    ex.stop()


@pytest.fixture(scope="module")
def main_page(explorer, browser):
    page, session = open_page(browser, explorer, width=1280, height=760, timeout=90.0)
    yield page, session
    page.close()


def _screen(page, session, points_view: np.ndarray) -> tuple[np.ndarray, dict]:
    """Page pixels (K, 2) of view positions (K, 3) of the map, through the client's camera."""
    cam = session.client.camera
    box = page.locator("canvas").first.bounding_box()
    uv = project(np.asarray(points_view) + VIEW_ORIGIN, cam.position, cam.wxyz, cam.fov, cam.aspect)
    return np.stack([box["x"] + uv[:, 0] * box["width"], box["y"] + uv[:, 1] * box["height"]], axis=1), box


def _cube_corners(session) -> np.ndarray:
    s = session.map_view.frame.size
    return np.array([[x, y, z] for x in (0, s) for y in (0, s) for z in (0, s)], dtype=float)


def test_opens_on_the_whole_robot_with_the_certified_interval(main_page) -> None:
    page, s = main_page
    assert s.entry.name == "spatial6-full.h5" and len(s.entry.smap) == 981_663
    wait_for(lambda: s.readout.cert is not None, 30, what="the certificate")
    cell = readout_text(page, "certified interval [r_lo, r_hi]")
    m = re.search(r"\[\s*([0-9.]+)\s*,\s*([0-9.]+|none proven)\s*\]", cell)
    assert m, cell
    assert float(m.group(1)) == pytest.approx(s.readout.cert.r_lo, abs=1e-4) and float(m.group(1)) > 0
    assert "ms" in readout_text(page, "proof")
    # the small maps stay in the Map tab's list
    labels = " ".join(s.map_file.list.dropdown.options)
    assert "spatial6.h5" in labels and "planar3.h5" in labels


def test_default_camera_frames_the_map_clear_of_the_control_panel(main_page) -> None:
    page, s = main_page
    px, canvas = _screen(page, s, _cube_corners(s))
    panel_left = page.get_by_role("tab", name="Explore").bounding_box()["x"] - 12
    assert np.all(np.isfinite(px))
    assert px[:, 0].max() < panel_left, (px[:, 0].max(), panel_left)  # the map view's cube left of the panel
    assert px[:, 0].min() > canvas["x"] and px[:, 1].min() > canvas["y"]
    assert px[:, 1].max() < canvas["y"] + canvas["height"]


def test_click_on_a_box_shows_it(main_page) -> None:
    page, s = main_page
    geo = s.map_view.geometry
    assert s.map_view.drawing == "cubes" and len(geo) > 0
    cam = np.asarray(s.client.camera.position) - VIEW_ORIGIN
    k = int(np.argmin(np.linalg.norm(geo.centres - cam, axis=1) - 0.5 * geo.sizes.min(axis=1)))  # nearest the eye
    px, _ = _screen(page, s, geo.centres[[k]])
    page.mouse.click(float(px[0, 0]), float(px[0, 1]))
    picked = wait_for(lambda: s.inspector.picked is not None, 30, what="the click to pick a box")
    assert picked and s.inspector.picked in set(geo.rows.tolist())
    text = s.inspector.md.content
    assert f"box #{s.inspector.picked}" in text and "panda_joint4" in text and "produced by the map's run" in text
    assert "certificate:" in text and "every value of panda_joint7" in text
    assert not s.inspector.refine_button.disabled and s.inspector.highlight.visible
    page.get_by_text(f"box #{s.inspector.picked}").first.wait_for(state="visible", timeout=60_000)  # in the page too


def test_rectangle_selection_sets_the_refine_region(main_page) -> None:
    page, s = main_page
    px, _ = _screen(page, s, _cube_corners(s))
    (x0, y0), (x1, y1) = px.min(axis=0), px.max(axis=0)
    page.keyboard.down("Shift")
    page.mouse.move(float(x0) + 2, float(y0) + 2)
    page.mouse.down()
    for t in np.linspace(0.2, 1.0, 5):
        page.mouse.move(float(x0 + t * (x1 - x0)), float(y0 + t * (y1 - y0)))
    page.mouse.up()
    page.keyboard.up("Shift")
    wait_for(lambda: s.inspector.selection is not None, 30, what="the rectangle selection")
    around, w, count = s.inspector.selection
    smap = s.entry.smap
    assert 0 < count <= len(s.map_view.geometry)
    refine = s.map_file.refine
    assert refine.around is not None and np.allclose(refine.around, around)
    assert refine.half_width.value == pytest.approx(w) and w > 0
    assert np.all(around[smap.searched] >= smap.search_lower[smap.searched] - 1e-9)
    assert np.all(around[smap.searched] <= smap.search_upper[smap.searched] + 1e-9)
    assert "selection" in s.inspector.md.content


def test_certify_the_planners_path(main_page) -> None:
    page, s = main_page
    page.get_by_role("tab", name="Planner").click()
    page.get_by_role("button", name="Run planner").click()
    wait_for(lambda: s.planner.result is not None and not s.planner.run_button.disabled, 120, what="the planner")
    page.get_by_role("button", name="Certify path (planner's result)").click()
    v = wait_for(lambda: s.planner.certifier.verdict, 120, what="the path certificate")
    assert s.planner.certifier.wait(60), "the certificate's thread did not end"  # it hands the drawing to the worker last
    assert len(v.path) == len(s.planner.result.iterates) and v.verdict in ("free", "crosses", "undecided")
    s.worker.idle(30)
    assert s.client.scene.get_handle_by_name("/map/certified/plan") is not None
    page.get_by_text("path certificate:").first.wait_for(state="visible", timeout=60_000)
    page.get_by_role("tab", name="Explore").click()
