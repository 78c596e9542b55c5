"""Regenerate docs/screenshots/ in headless Chromium: ``python scripts/screenshots.py``.

Views: the explorer on data/spatial6.h5 (robot, slice, readout), the planner tab after a
run (iterates in the map view, uPlot plots), a computation in progress, data/planar3.h5
(the whole map as points, the lighter drawing) after a free-floating joint motion, and the
end-effector gizmo dragged towards the singular sheet (the arm lags, the amplification
grows), "Refine here" while its boxes stream into the slice, and the explorer on the whole
robot's map (data/spatial6-full.h5, the README's picture).  ``--only gizmo`` (or
``spatial6``, ``planar3``, ``refine``, ``full``) rewrites only those views.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from playwright.sync_api import sync_playwright

from app.logic.configuration import joint_bounds
from app.logic.maps import DATA_DIR, prepare
from app.logic.pose import pose_from_matrix
from app.scene.map_view import VIEW_ORIGIN
from app.server import Explorer

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests" / "app"))  # the browser helpers of the tests
from helpers.browser import canvas_variance, chromium_path, drag_gizmo, open_page, wait_for  # noqa: E402

OUT = ROOT / "docs" / "screenshots"


class _Skip(Exception):
    """A view left out by ``--only``."""


def gizmo_shot(browser, out: Path) -> None:
    """The gizmo dragged from a configuration near the singular sheet into it (no keep-clear)."""
    entry, robot = prepare(str(DATA_DIR / "spatial6.h5"), None)
    ex = Explorer(entry, robot, host="127.0.0.1", port=0)
    try:
        page, s = open_page(browser, ex, width=1600, height=1100)  # tall: the gizmo's readout in view
        smap = s.entry.smap
        lo, hi = joint_bounds(robot, smap)
        pts = lo + (hi - lo) * np.random.default_rng(3).random((2000, robot.n))
        c = smap.certified_clearance(pts)
        ok = np.flatnonzero((np.asarray(c.bound) == "map") & (c.value > 0.03) & (c.value < 0.08))
        s.set_q(pts[ok[0]])
        s.worker.idle(10)
        s.gizmo.snap()
        h = smap.clearance_and_gradient(s.q)[1]
        p_in, R_in = robot.end_effector_pose(np.clip(s.q - 0.25 * h, lo, hi))
        t = np.eye(4)
        t[:3, :3], t[:3, 3] = R_in, p_in + np.array([0.0, 0.0, 0.04])
        drag_gizmo(s, *pose_from_matrix(t))
        wait_for(lambda: s.gizmo.stats.steps > 0, 20, what="the chase")
        wait_for(lambda: not s.gizmo.chasing, 60, what="the chase to end")
        s.worker.idle(10)
        time.sleep(3.0)
        page.screenshot(path=str(out / "gizmo-singular-spatial6.png"), timeout=180_000)  # software WebGL: slow frames
        print(f"wrote {out / 'gizmo-singular-spatial6.png'}", flush=True)
        page.close()
    finally:
        ex.stop()


def refine_shot(browser, out: Path) -> None:
    """"Refine here" (W 0.15, epsilon 0.012) on data/spatial6.h5 once 2,000 of the boxes found so far
    meet the slice: the coarse slice with the sub-box left out, those boxes in it; then cancelled."""
    entry, robot = prepare(str(DATA_DIR / "spatial6.h5"), None)
    ex = Explorer(entry, robot, host="127.0.0.1", port=0)
    try:
        page, s = open_page(browser, ex, width=1400, height=900, timeout=120)
        smap = s.entry.smap
        s.set_q(smap.centre[len(smap) // 2])  # on the singular sheet
        s.worker.idle(30)
        page.get_by_role("tab", name="Map").click()
        centre = VIEW_ORIGIN + s.map_view.frame.point(s.q)  # the sub-box, seen from behind, above
        s.client.camera.position = tuple(centre + np.array([0.1, 1.1, 0.9]))
        s.client.camera.look_at = tuple(centre)
        panel = s.map_file.refine
        panel.half_width.value, panel.epsilon.value = 0.15, 0.012
        panel.start()
        wait_for(lambda: panel.stream_drawn and max(panel.stream_drawn) >= 2000, 900, step=0.2, what="streamed boxes in the slice")
        s.worker.idle(20)
        time.sleep(4.0)  # software WebGL: a few slow frames
        page.screenshot(path=str(out / "refine-streaming-spatial6.png"), timeout=180_000)
        print(f"wrote {out / 'refine-streaming-spatial6.png'}", flush=True)
        panel.cancel()
        page.close()
    finally:
        ex.stop()


def full_shot(browser, out: Path) -> None:
    """The explorer as it opens on data/spatial6-full.h5: five joints over their limits, the slice through the start."""
    entry, robot = prepare(str(DATA_DIR / "spatial6-full.h5"), None)
    ex = Explorer(entry, robot, host="127.0.0.1", port=0)
    try:
        page, s = open_page(browser, ex, width=1600, height=900, timeout=180)
        wait_for(lambda: canvas_variance(page) > 50.0, 60, what="a non-blank canvas")
        s.worker.idle(30)
        time.sleep(4.0)  # software WebGL: a few slow frames
        page.screenshot(path=str(out / "explorer-spatial6-full.png"), timeout=180_000)
        print(f"wrote {out / 'explorer-spatial6-full.png'}", flush=True)
        page.close()
    finally:
        ex.stop()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python scripts/screenshots.py")
    p.add_argument("--out", default=str(OUT))
    p.add_argument("--only", choices=["spatial6", "planar3", "gizmo", "refine", "full"], action="append",
                   help="only these views (repeatable; default all)")
    args = p.parse_args(argv)
    only = set(args.only or ["spatial6", "planar3", "gizmo", "refine", "full"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    def shot(page, name: str) -> None:
        wait_for(lambda: canvas_variance(page) > 50.0, 30, what="a non-blank canvas")
        time.sleep(1.5)
        page.screenshot(path=str(out / name))
        print(f"wrote {out / name}", flush=True)

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium_path(), headless=True)
        if "gizmo" in only:
            gizmo_shot(browser, out)
        if "refine" in only:
            refine_shot(browser, out)
        if "full" in only:
            full_shot(browser, out)
        entry, robot = prepare(str(DATA_DIR / "spatial6.h5"), None)
        ex = Explorer(entry, robot, host="127.0.0.1", port=0)
        try:
            if "spatial6" not in only:
                raise _Skip
            page, s = open_page(browser, ex)
            shot(page, "explorer-spatial6.png")
            page.get_by_role("tab", name="Planner").click()
            page.get_by_role("button", name="Run planner").click()
            wait_for(lambda: s.planner.result is not None, 60, what="the planner")
            s.worker.idle(10)
            shot(page, "planner-spatial6.png")
            page.get_by_role("tab", name="Compute").click()
            page.get_by_role("button", name="Start computation").click()
            wait_for(lambda: s.compute.job is not None and s.compute.progress.value > 0, 120, what="progress")
            shot(page, "compute-spatial6.png")
            s.compute.cancel()
            page.close()
        except _Skip:
            pass
        finally:
            ex.stop()
        entry, robot = prepare(str(DATA_DIR / "planar3.h5"), None)
        ex = Explorer(entry, robot, host="127.0.0.1", port=0)
        try:
            if "planar3" not in only:
                raise _Skip
            page, s = open_page(browser, ex)
            s.floating = True
            s.floating_box.value = True
            q0 = s.q.copy()
            for t in np.linspace(0, 1, 25):  # a loop in joint space: the spacecraft drifts and turns
                s.set_q(q0 + np.array([0.9 * np.sin(np.pi * t), -0.6 * t, 0.3 * np.sin(2 * np.pi * t)]))
                s.worker.idle(10)
            shot(page, "explorer-planar3-free-floating.png")
            page.close()
        except _Skip:
            pass
        finally:
            ex.stop()
        browser.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
