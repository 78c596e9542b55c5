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
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from app.maps import DATA_DIR
from app.testing import chromium_path, wait_for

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
    assert meta["plan"] and meta["frames"] > 1 and meta["boxes"] == 57969
    for name in ("index.html", "viewer.html", "scene.viser", "fig2.png", "fig3.png", "fig4.png", "provenance.html"):
        assert (review_folder / name).stat().st_size > 0, name
    index = (review_folder / "index.html").read_text()
    assert "viewer.html?playbackPath=scene.viser" in index and "fig4.png" in index
    prov = (review_folder / "provenance.html").read_text()
    assert "389c8422ee192973" in prov and "epsilon 0.05 rad" in prov  # the map's digest and epsilon, from the file


def test_review_renders_from_a_static_server(static_server, review_folder, tmp_path):
    path = chromium_path()
    if path is None:
        pytest.fail("the browser tests need Debian's chromium: apt-get install -y chromium (scripts/test.sh does it)")
    from PIL import Image
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=path, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto(static_server + "/index.html")
            frame = page.frame_locator("#viewer")
            canvas = frame.locator("canvas").first
            canvas.wait_for(timeout=60_000)

            def drawn() -> float:
                img = np.asarray(Image.open(io.BytesIO(canvas.screenshot())).convert("RGB"), dtype=np.int64)
                background = np.median(img.reshape(-1, 3), axis=0)  # the clear colour covers most of the canvas
                differs = np.abs(img - background).sum(axis=-1) > 30
                return float(differs.mean())

            frac = wait_for(lambda: drawn() > 0.01 and drawn(), 90, step=0.5, what="a drawn playback canvas")
            assert frac > 0.01
            page.screenshot(path=str(tmp_path / "review.png"))
            assert page.locator("img[src='fig2.png']").evaluate("i => i.naturalWidth") > 100
        finally:
            browser.close()
