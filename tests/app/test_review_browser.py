"""The review folder (``smap-explorer review``) renders from a plain static server, no explorer running.

The folder is written by the command line in a subprocess, served by ``python -m
http.server`` in another on a free loopback port, and opened in headless Chromium: the
playback canvas must show non-background pixels (the robot, the slice's boxes).
"""

from __future__ import annotations

import io
import json
import socket
import subprocess
import sys
import urllib.request
from pathlib import Path

import numpy as np
import pytest

import smap_core
from app.logic.maps import DATA_DIR
from smap_core.maps.smap import load_map
from helpers.browser import chromium_path, wait_for

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]
ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def review_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("review") / "spatial6-review"
    r = subprocess.run([sys.executable, "-m", "app", "review", str(DATA_DIR / "spatial6.h5"), "--out", str(out),
                        "--plan", "--q0=0.6,-0.7,-0.32,0.1,1.2,0", "--cost", "joint:3", "--mask", "1,2,3"],
                       capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    return out


@pytest.fixture(scope="module")
def static_server(review_folder):
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "http.server", str(port), "--bind", "127.0.0.1", "-d", str(review_folder)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"

    def up() -> bool:
        try:
            return urllib.request.urlopen(url + "/review.json", timeout=1).status == 200
        except OSError:
            return False

    try:
        wait_for(up, 20, what="the static server")
        yield url
    finally:
        proc.terminate()
        proc.wait(10)


def test_review_folder_contents(review_folder):
    meta = json.loads((review_folder / "review.json").read_text())
    assert meta["plan"] and meta["frames"] > 1 and meta["boxes"] == len(load_map(DATA_DIR / "spatial6.h5").status)
    for name in ("index.html", "viewer.html", "scene.viser", "fig2.png", "fig3.png", "fig4.png", "provenance.html"):
        assert (review_folder / name).stat().st_size > 0, name
    index = (review_folder / "index.html").read_text()
    assert "viewer.html?playbackPath=scene.viser" in index and "fig4.png" in index
    prov = (review_folder / "provenance.html").read_text()
    digest = smap_core.load_map(DATA_DIR / "spatial6.h5").robot_digest[:16]
    assert digest in prov and "epsilon 0.05 rad" in prov  # the map's digest and epsilon, from the file


def test_review_page_and_figures_are_served(static_server):
    index = urllib.request.urlopen(static_server + "/index.html", timeout=10).read().decode()
    assert '<iframe id="viewer" src="viewer.html?playbackPath=scene.viser"' in index
    for name in ("fig2.png", "fig3.png", "fig4.png", "scene.viser", "provenance.html"):
        body = urllib.request.urlopen(f"{static_server}/{name}", timeout=10).read()
        assert len(body) > 1000, name
    assert urllib.request.urlopen(static_server + "/fig2.png", timeout=10).read()[:8] == b"\x89PNG\r\n\x1a\n"


def test_review_renders_from_a_static_server(static_server, tmp_path):
    """The page the review's iframe loads: viser's client playing scene.viser back, nothing else running."""
    path = chromium_path()
    if path is None:
        pytest.fail("the browser tests need Debian's chromium: apt-get install -y chromium (scripts/test.sh does it)")
    from PIL import Image
    from playwright.sync_api import sync_playwright

    from helpers.browser import HIDE_NOTIFICATIONS

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=path, headless=True)
        try:
            page = browser.new_page(viewport={"width": 900, "height": 600})
            logs: list[str] = []
            page.on("console", lambda m: logs.append(m.text))
            page.goto(static_server + "/viewer.html?playbackPath=scene.viser")
            canvas = page.locator("canvas").first
            canvas.wait_for(timeout=60_000)
            page.add_style_tag(content=HIDE_NOTIFICATIONS)
            wait_for(lambda: any("File loaded" in m for m in logs), 60, what="the client to load the recording")

            def drawn() -> float:
                try:  # software WebGL draws a few frames a second: a shot may time out, then try again
                    png = canvas.screenshot(timeout=20_000, animations="allow")
                except Exception:  # noqa: BLE001 - playwright's TimeoutError
                    return 0.0
                img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int64)
                background = np.median(img.reshape(-1, 3), axis=0)  # the clear colour covers most of the canvas
                return float((np.abs(img - background).sum(axis=-1) > 30).mean())

            frac = wait_for(drawn, 150, step=1.0, what="a drawn playback canvas")
            assert frac > 0.01, f"only {frac:.3%} of the canvas differs from the background"
            page.screenshot(path=str(tmp_path / "review.png"), timeout=30_000)
        finally:
            browser.close()
