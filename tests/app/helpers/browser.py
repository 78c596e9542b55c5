"""Helpers to drive the explorer in headless Chromium (browser tests, benchmarks/bench_explorer.py,
scripts/screenshots.py).

Playwright drives Debian's ``chromium`` binary (``executable_path``); browser downloads
are never needed.  Every helper waits on an explicit condition with a timeout.
"""

from __future__ import annotations

import asyncio
import io
import shutil
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from PIL import Image
from viser._messages import TransformControlsUpdateMessage

HIDE_NOTIFICATIONS = ".mantine-Notifications-root { display: none !important; }"
"""CSS that hides notifications (headless Chromium warns about software WebGL)."""


def chromium_path() -> str | None:
    """The system Chromium binary, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def wait_for(pred: Callable[[], Any], timeout: float = 20.0, step: float = 0.05, what: str = "condition") -> Any:
    """Poll ``pred`` until it returns something truthy; TimeoutError naming ``what`` otherwise."""
    deadline = time.monotonic() + timeout
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(step)


def open_page(browser: Any, explorer: Any, *, width: int = 1600, height: int = 900, timeout: float = 40.0):
    """A new page on the explorer and its server-side ``Session``, both ready (first slice drawn,
    the controls rendered in the page).

    Every wait, the page's own browser actions included, gets ``timeout`` seconds (at least
    Playwright's default 30): on a loaded machine a page loads and renders slowly.
    """
    before = set(explorer.sessions)
    page = browser.new_page(viewport={"width": width, "height": height})
    page.set_default_timeout(max(30.0, timeout) * 1000)
    page.goto(explorer.url, timeout=timeout * 1000)
    new = wait_for(lambda: sorted(set(explorer.sessions) - before), timeout, what="the client session")
    session = explorer.sessions[new[0]]  # client ids start at 0: compare lists, not ids
    wait_for(lambda: session.map_view.geometry is not None and session.last_readout is not None, timeout,
             what="the first slice and readout")
    session.worker.idle(timeout)
    page.locator("input.mantine-NumberInput-input").first.wait_for(state="visible", timeout=timeout * 1000)
    page.add_style_tag(content=HIDE_NOTIFICATIONS)
    return page, session


def readout_text(page: Any, row: str = "distance (exact)") -> str:
    """The value cell of a readout row as the browser shows it."""
    return page.locator("tr", has_text=row).first.inner_text().replace(row, "").strip()


def canvas_variance(page: Any) -> float:
    """Pixel variance of the 3-D canvas (0 for a blank canvas)."""
    png = page.locator("canvas").first.screenshot()
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float64)
    return float(img.var())


def set_number(page: Any, index: int, value: float) -> None:
    """Type ``value`` into the ``index``-th number box (a slider's box or a number input) and press Enter."""
    box = page.locator("input.mantine-NumberInput-input").nth(index)
    box.fill(f"{value:.6f}")
    box.press("Enter")


def fill_input(page: Any, current_value: str, text: str) -> None:
    """Type ``text`` into the text input that now shows ``current_value`` and press Enter."""
    el = page.locator(f'input[value="{current_value}"]').first.element_handle()
    el.fill(text)
    el.press("Enter")


def drag_gizmo(session: Any, position: Any, wxyz: Any, timeout: float = 10.0) -> None:
    """Deliver a gizmo update to the server as the browser would send it while dragging.

    A ``TransformControlsUpdateMessage`` for ``/ee_target`` goes through viser's own message
    dispatch on the server's event loop (pose update, then the ``on_update`` callbacks on
    viser's thread pool), so everything after the browser's websocket is the real path.
    """
    client = session.client
    scene = client.scene
    msg = TransformControlsUpdateMessage(name=session.gizmo.handle.name,
                                         wxyz=tuple(float(x) for x in wxyz),
                                         position=tuple(float(x) for x in position),
                                         owner=scene._owner_id)
    before = session.gizmo.goal
    loop = session.explorer.server._event_loop
    fut = asyncio.run_coroutine_threadsafe(scene._websock_interface._handle_incoming_message(client.client_id, msg), loop)
    fut.result(timeout)
    # the on_update callbacks run on viser's thread pool: return once the panel holds the new goal,
    # so that a caller's next look at the chase (its stats, ``chasing``) is about this drag
    wait_for(lambda: session.gizmo.goal is not before, timeout, what="the gizmo update to reach its handler")


def open_pages(browser: Any, explorer: Any, count: int, *, width: int = 800, height: int = 500,
               timeout: float = 120.0) -> list[tuple[Any, Any]]:
    """``count`` new pages and their sessions: each page connects before the next one starts
    loading, then all are waited for together (first slice and readout), so loading overlaps."""
    out = []
    for _ in range(count):
        before = set(explorer.sessions)
        page = browser.new_page(viewport={"width": width, "height": height})
        page.goto(explorer.url, wait_until="commit", timeout=timeout * 1000)
        new = wait_for(lambda: sorted(set(explorer.sessions) - before), timeout, what="the client session")
        out.append((page, explorer.sessions[new[0]]))
    for page, session in out:
        wait_for(lambda: session.map_view.geometry is not None and session.last_readout is not None, timeout,
                 what="the first slice and readout")
        session.worker.idle(timeout)
        page.wait_for_load_state("load", timeout=timeout * 1000)
        page.add_style_tag(content=HIDE_NOTIFICATIONS)
    return out
