"""The explorer with no map (``smap-explorer --robot spatial6``) in headless Chromium: the readout
certifies on demand (``[r_lo, r_hi]`` and the proof's time), the proven ball follows the
sliders, and "Certify path" on the gizmo's recorded motion draws its verdict in the map view.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from helpers.browser import drag_gizmo, open_page, readout_text, set_number, wait_for

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]


@pytest.fixture(scope="module")
def explorer():
    from app.logic.maps import prepare
    from app.server import Explorer

    entry, robot = prepare(None, "spatial6")
    ex = Explorer(entry, robot, host="127.0.0.1", port=0)
    yield ex
    ex.stop()


@pytest.fixture(scope="module")
def main_page(explorer, browser):
    page, session = open_page(browser, explorer, width=1280, height=760, timeout=90.0)
    yield page, session
    page.close()


def _interval(page) -> tuple[float, str] | None:
    """The page's certified interval ``(r_lo, r_hi text)``; None while it reads "proving..."."""
    cell = readout_text(page, "certified interval [r_lo, r_hi]")
    m = re.search(r"\[\s*([0-9.]+)\s*,\s*([0-9.]+|none proven)\s*\]", cell)
    assert m or "proving" in cell, cell
    return (float(m.group(1)), m.group(2)) if m else None


def _shows(page, r_lo: float) -> bool:
    """Whether the page's certified interval starts at ``r_lo`` (to 1e-4)."""
    shown = _interval(page)
    return shown is not None and abs(shown[0] - r_lo) < 1e-4


def test_certified_readout_without_a_map(main_page) -> None:
    page, s = main_page
    assert s.entry.placeholder and len(s.entry.smap) == 0
    c = wait_for(lambda: s.readout.cert, 30, what="the certificate")
    assert c.inside and c.r_lo > 0 and c.source == "boxes"
    wait_for(lambda: (c := s.readout.cert) is not None and _shows(page, c.r_lo), 60, what="the page's interval")
    assert s.readout.proof.ball.visible and s.readout.proof.radius == pytest.approx(s.readout.cert.r_lo)
    assert "no map" not in readout_text(page, "det J*")  # the robot's rows stay
    # a slider move certifies the new configuration
    lo, hi = s.joint_sliders[0].min, s.joint_sliders[0].max
    target = round(lo + 0.3 * (hi - lo), 3)
    set_number(page, 0, target)
    wait_for(lambda: s.readout.cert is not None and abs(s.readout.cert.q[0] - target) < 1e-6, 60,
             what="the certificate at the moved slider")
    s.worker.idle(30)
    wait_for(lambda: (c := s.readout.cert) is not None and _shows(page, c.r_lo), 60,
             what="the page's interval at the moved slider")
    assert np.allclose(s.readout.proof.ball.position, s.map_view.frame.point(s.readout.cert.q), atol=1e-5)


def test_certify_the_recorded_gizmo_motion(main_page) -> None:
    page, s = main_page
    s.gizmo.record.value = True
    s.gizmo._forget()
    p = np.array(s.gizmo.handle.position, dtype=float)
    drag_gizmo(s, p + np.array([0.0, 0.0, -0.06]), s.gizmo.handle.wxyz)
    wait_for(lambda: not s.gizmo.chasing and len(s.gizmo.recorded) >= 2, 120, what="the recorded chase")
    page.get_by_role("button", name="Certify path (recorded motion)").click()
    v = wait_for(lambda: s.gizmo.certifier.verdict, 120, what="the path certificate")
    assert s.gizmo.certifier.wait(60), "the certificate's thread did not end"  # it hands the drawing to the worker last
    assert v.verdict in ("free", "crosses", "undecided") and len(v.path) == len(s.gizmo.recorded)
    s.worker.idle(30)
    assert s.client.scene.get_handle_by_name("/map/certified/motion") is not None
    assert v.verdict in s.gizmo.certifier.md.content
