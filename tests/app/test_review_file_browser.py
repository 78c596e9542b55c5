"""The one-file review (``smap-explorer review MAP --out review.html``) opened from disk
(``file://``) in headless Chromium, with no server of any kind: the figures load (embedded
images decode) and the 3-D playback's canvas shows the scene.
"""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import smap_core
from app.logic.maps import DATA_DIR
from helpers.browser import chromium_path, wait_for

pytestmark = [pytest.mark.browser, pytest.mark.timeout(400)]

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def review_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("review") / "review.html"
    r = subprocess.run([sys.executable, "-m", "app", "review", str(DATA_DIR / "spatial6.h5"), "--out", str(out)],
                       capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    assert out.is_file() and [p.name for p in out.parent.iterdir()] == ["review.html"]  # no folder left behind
    return out


def test_one_file_review_is_self_contained(review_file) -> None:
    page = review_file.read_text()
    assert "srcdoc=" in page and "__VISER_EMBED_DATA__" in page and "data:image/png;base64," in page
    assert "viewer.html" not in page and "scene.viser\"" not in page and "provenance.html" not in page
    assert smap_core.load_map(DATA_DIR / "spatial6.h5").robot_digest[:16] in page  # the map's robot digest, from the provenance


def test_one_file_review_opens_from_file_url(review_file) -> None:
    path = chromium_path()
    if path is None:
        pytest.fail("the browser tests need Debian's chromium: apt-get install -y chromium (scripts/test.sh does it)")
    from PIL import Image
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=path, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1000, "height": 800})
            page.goto(review_file.as_uri(), timeout=120_000)
            sizes = page.evaluate("Array.from(document.images).map(i => i.complete ? i.naturalWidth : -1)")
            assert len(sizes) >= 2 and all(w > 100 for w in sizes), sizes  # fig2, fig3 decoded from the page
            viewer = page.frame_locator("#viewer")
            canvas = viewer.locator("canvas").first
            canvas.wait_for(timeout=120_000)

            def drawn() -> float:
                try:  # software WebGL draws a few frames a second: a shot may time out, then try again
                    png = canvas.screenshot(timeout=20_000, animations="allow")
                except Exception:  # noqa: BLE001 - playwright's TimeoutError
                    return 0.0
                img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int64)
                h, w = img.shape[:2]
                img = img[int(0.4 * h):, int(0.3 * w):]  # clear of the software-WebGL notification (top left)
                background = np.median(img.reshape(-1, 3), axis=0)
                return float((np.abs(img - background).sum(axis=-1) > 30).mean())

            frac = wait_for(drawn, 240, step=1.0, what="a drawn playback canvas")
            assert frac > 0.01, f"only {frac:.3%} of the canvas differs from the background"
        finally:
            browser.close()
