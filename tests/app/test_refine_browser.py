"""The explorer's "Refine here" and "Export review" (Map tab) in headless Chromium.

The explorer serves the spatial6-small map; "Refine here" on a small sub-box around the
current configuration runs in the background process, streams its boxes into the slice
and ends with more boxes in the slice;
"Export review" writes the review folder of the current view.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from helpers.browser import chromium_path, open_page, wait_for

pytestmark = [pytest.mark.browser, pytest.mark.timeout(480)]


@pytest.fixture(scope="module")
def explorer(small_spatial_map, tmp_path_factory):
    from app.logic.maps import prepare
    from app.server import Explorer

    path = tmp_path_factory.mktemp("maps") / "small.h5"
    small_spatial_map.save(path)
    entry, robot = prepare(str(path), None)
    ex = Explorer(entry, robot, host="127.0.0.1", port=0)
    yield ex
    ex.stop()


@pytest.fixture(scope="module")
def page_session(explorer):
    path = chromium_path()
    if path is None:
        pytest.fail("the browser tests need Debian's chromium: apt-get install -y chromium (scripts/test.sh does it)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=path, headless=True)
        page, session = open_page(b, explorer, width=1280, height=800)
        yield page, session
        page.close()
        b.close()


def test_refine_here_adds_boxes_to_the_slice(page_session):
    page, s = page_session
    smap = s.entry.smap
    s.set_q(smap.centre[len(smap) // 2])  # a configuration on the singular sheet; the slice follows it
    s.worker.idle(30)
    wait_for(lambda: s._slice_key is not None, 30, what="the slice at the new configuration")
    before_total, before_drawn, before_boxes = s.map_view.geometry.total, len(s.map_view.geometry), len(smap)
    panel = s.map_file.refine
    panel.half_width.value = 0.02
    panel.epsilon.value = 0.012
    page.get_by_role("tab", name="Map").click()
    page.get_by_role("button", name="Refine here").click()
    wait_for(lambda: panel.job is not None, 30, what="the refinement to start")
    # a process spawn, the robot's load and the search: ~20 s alone, minutes on a loaded 2-core machine
    wait_for(lambda: s.entry.smap is not smap or "failed" in panel.status_md.content, 420, step=0.2,
             what="the refined map to be merged into the view")
    assert s.entry.smap is not smap, panel.status_md.content
    merged = s.entry.smap
    # the slice drawn for the merged map (its key starts with the entry's id), not the old one
    wait_for(lambda: s._slice_key is not None and s._slice_key[0] == id(s.entry) and s.entry.smap is merged, 60,
             what="the slice of the refined map")
    s.worker.idle(30)
    assert len(merged) > before_boxes
    assert len(s.map_view.geometry) > before_drawn and s.map_view.geometry.total > before_total
    from smap_core.maps.merge import refinements

    (rec,) = refinements(merged)
    assert rec["epsilon"] == pytest.approx(0.012) and rec["half_width"] == pytest.approx(0.02)
    assert np.allclose(s.q, smap.centre[len(smap) // 2])  # the view kept its configuration
    assert "refined" in panel.status_md.content
    # the boxes streamed in before the job ended: the job sends them on its queue before "done" (one
    # ordered channel, so this does not depend on timing), and each batch was drawn in the slice
    kinds = [e[0] for e in panel.events]
    assert "done" in kinds and "boxes" in kinds[: kinds.index("done")], panel.events
    streamed = [e[2] for e in panel.events[: kinds.index("done")] if e[0] == "boxes"]
    assert streamed[-1] == rec["boxes"]  # every fine box arrived before the end
    assert panel.stream_drawn and max(panel.stream_drawn) > 0  # and some met the slice
    # the merged map replaced the streamed boxes
    wait_for(lambda: s.map_view.stream is None, 30, what="the streamed boxes to be removed")


def test_refine_here_bad_input_is_one_line(page_session):
    page, s = page_session
    panel = s.map_file.refine
    panel.epsilon.value = 1.0  # larger than the map's
    page.get_by_role("tab", name="Map").click()
    page.get_by_role("button", name="Refine here").click()
    wait_for(lambda: "larger than the map's epsilon" in panel.status_md.content, 20, what="the error line")
    assert "\n" not in panel.status_md.content


def test_export_review_writes_the_folder(page_session, tmp_path):
    page, s = page_session
    panel = s.map_file.review
    target = tmp_path / "review"
    panel.folder.value = str(target)
    page.get_by_role("tab", name="Map").click()
    page.get_by_role("button", name="Export review").click()
    wait_for(lambda: panel.last is not None or "failed" in panel.status_md.content, 420, step=0.2, what="the export")
    assert panel.last is not None, panel.status_md.content
    meta = json.loads((target / "review.json").read_text())
    assert meta["boxes"] == len(s.entry.smap) and meta["axes"] == list(s.slice.axes)
    assert np.allclose(meta["q0"], s.q)
    for name in ("index.html", "viewer.html", "scene.viser", "fig2.png", "fig3.png", "provenance.html"):
        assert (target / name).stat().st_size > 0
    prov = (target / "provenance.html").read_text()
    assert s.entry.smap.robot_digest[:16] in prov and f"{len(s.entry.smap)} boxes" in prov  # smap info's lines
