"""The explorer on a 7-joint map of rank J* < 6 (spatial7) in headless Chromium: seven joint
sliders, the sigma_min J* readout, a slice over other searched joints, the gizmo through J* (6x7).

One page on the sampled map of ``tests/seven_map.py`` (1,623 boxes); run niced, like the other
browser tests.
"""

from __future__ import annotations

import numpy as np
import pytest

from helpers.browser import chromium_path, drag_gizmo, open_page, readout_text, set_number, wait_for

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]


@pytest.fixture(scope="module")
def page_and_session(seven_map_path):
    from playwright.sync_api import sync_playwright

    from app.logic.maps import prepare
    from app.server import Explorer

    path = chromium_path()
    if path is None:
        pytest.fail("the browser tests need Debian's chromium: apt-get install -y chromium (scripts/test.sh does it)")
    entry, robot = prepare(str(seven_map_path), None)
    explorer = Explorer(entry, robot, host="127.0.0.1", port=0)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=path, headless=True)
            page, session = open_page(browser, explorer, width=1280, height=900, timeout=120)
            yield page, session
            browser.close()
    finally:
        explorer.stop()


def test_seven_sliders_and_the_sigma_min_readout(page_and_session) -> None:
    page, s = page_and_session
    names = [f"panda_joint{i}" for i in range(1, 8)]
    assert list(s.robot.joint_names) == names and len(s.joint_sliders) == 7
    for name in names:  # each joint's slider, labelled by its name, in the page
        assert page.get_by_text(name, exact=True).count() >= 1, name
    assert page.get_by_role("slider").count() >= 7
    r = s.last_readout
    assert r.singularity == "rank"
    assert readout_text(page, "sigma_min J*") == f"{float(s.robot.sigma_min(s.q)):.4e}"
    assert page.locator("td", has_text="det J*").filter(has_not_text="J*^T").count() == 0
    # panda_joint4 (the fourth number box) towards the set: the readout follows
    before = readout_text(page, "sigma_min J*")
    target = float(s.q[3] - 0.05)
    set_number(page, 3, target)
    wait_for(lambda: abs(s.q[3] - target) < 1e-5, 30, what="panda_joint4 to move")
    s.worker.idle(20)
    want = f"{float(s.robot.sigma_min(s.q)):.4e}"
    wait_for(lambda: readout_text(page, "sigma_min J*") == want != before, 30, what="the sigma_min readout")


def test_slice_over_other_searched_joints(page_and_session) -> None:
    page, s = page_and_session
    for label, joint in (("x axis", "panda_joint5"), ("y axis", "panda_joint6")):
        page.get_by_label(label).click()
        page.get_by_role("option", name=joint, exact=True).click()
    wait_for(lambda: s.slice.axes[:2] == (4, 5), 30, what="the slice axes")
    s.worker.idle(20)
    wait_for(lambda: s.map_view.frame is not None and tuple(s.map_view.frame.axes) == s.slice.axes, 30,
             what="the map view's frame")
    coords, values = s.slice.fixed(s.entry.smap.searched)
    assert 6 not in coords and 4 not in coords and 5 not in coords  # held joint 7 is never a slab
    smap = s.entry.smap
    want = np.all([(smap.lower[:, j] <= v + s.slice.half_thickness) & (smap.upper[:, j] >= v - s.slice.half_thickness)
                   for j, v in zip(coords, values)], axis=0)
    wait_for(lambda: s.map_view.geometry is not None and s.map_view.geometry.total == int(want.sum()), 30,
             what="the slice over panda_joint5, panda_joint6")


def test_gizmo_drives_the_arm_through_a_6x7_jacobian(page_and_session) -> None:
    page, s = page_and_session
    page.get_by_text("Free-floating", exact=True).click()
    wait_for(lambda: s.floating, 10, what="free-floating on")
    s.gizmo.snap()
    s.worker.idle(10)
    q0 = s.q.copy()
    pos, wxyz = np.array(s.gizmo.handle.position), np.array(s.gizmo.handle.wxyz)
    drag_gizmo(s, pos + np.array([0.0, 0.02, 0.01]), wxyz)
    wait_for(lambda: not np.allclose(s.q, q0), 30, what="the gizmo to move the joints")
    wait_for(lambda: not s.gizmo.chasing, 90, what="the chase to end")
    s.worker.idle(10)
    assert s.gizmo.stats.kind == "generalized" and s.gizmo.stats.steps > 0 and s.q[6] == 0.0  # held
    assert s.gizmo.stats.error_m < 0.02
    wait_for(lambda: "J* (free-floating" in readout_text(page, "Jacobian in use"), 30, what="J* in the page")
    assert readout_text(page, "det of J used") == "-"
    assert not s.worker_errors


def test_map_list_with_a_seven_joint_map(page_and_session, tmp_path) -> None:
    page, s = page_and_session
    page.get_by_role("tab", name="Map").click()
    entry = s.entry
    s.map_file.list.dropdown.value = "shipped: spatial6.h5"  # for spatial6: refused, the map stays
    page.get_by_role("button", name="Open selected").click()
    s.worker.idle(30)
    assert s.entry is entry and not s.worker_errors
    half = entry.smap.subset(entry.smap.lower[:, 0] < 0.4)  # another 7-joint map of rank J* < 6, saved
    half.save(tmp_path / "half.h5")
    s.map_file.list.saved.append(tmp_path / "half.h5")
    s.map_file.list.refresh()
    s.map_file.list.dropdown.value = f"saved: {tmp_path / 'half.h5'}"
    page.get_by_role("button", name="Open selected").click()
    wait_for(lambda: s.entry.path is not None and s.entry.path.name == "half.h5", 30, what="half.h5 opened")
    s.worker.idle(30)
    assert len(s.entry.smap) == len(half) and s.entry.smap.singularity == "rank"
    wait_for(lambda: "rank J* < 6" in page.locator("body").inner_text(), 30, what="the map's description")
    assert s.last_readout.singularity == "rank" and len(s.joint_sliders) == 7
