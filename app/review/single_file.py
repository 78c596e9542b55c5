"""A one-file review: ``smap-explorer review MAP --out review.html``.

``write_review_file`` writes the review folder (``app.review.writer``) in a temporary folder
beside ``out`` and folds it into one HTML file that opens from disk (``file://``), e.g. as an
e-mail attachment:

* the 3-D playback: viser's client with the recording embedded (``scene.html``, as
  ``StateSerializer.as_html`` writes it) in an ``<iframe srcdoc=...>``: no fetch, so no
  HTTP server;
* the figures as ``data:image/png;base64`` images;
* the provenance page's body in a section of the same page.

The file is written under a temporary name and renamed into place: a failure leaves
nothing half-written (and no folder behind).
"""

from __future__ import annotations

import base64
import html
import os
import re
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from app.review.writer import SCENE_HTML, ReviewResult, write_review
from smap_core.errors import SmapError


def _body(page: str) -> str:
    m = re.search(r"<body>(.*)</body>", page, flags=re.S)
    return m.group(1) if m else page


def fold(folder: Path) -> str:
    """One HTML page from a review folder (``index.html``, ``scene.html``, the PNGs, ``provenance.html``)."""
    index = (folder / "index.html").read_text()
    scene = (folder / SCENE_HTML).read_text()
    frame = f'<iframe id="viewer" title="3-D playback" srcdoc="{html.escape(scene, quote=True)}"></iframe>'
    index = re.sub(r'<iframe id="viewer"[^>]*></iframe>', lambda _: frame, index, count=1)
    index = re.sub(r'<p><a href="viewer.html\?playbackPath=scene.viser">[^<]*</a></p>', "", index)
    index = index.replace("viser's client playing back <code>scene.viser</code>",
                          "viser's client with the recording embedded in this file")

    def inline(m: re.Match) -> str:
        name = m.group(1)
        data = base64.b64encode((folder / name).read_bytes()).decode("ascii")
        return f"src='data:image/png;base64,{data}'"

    index = re.sub(r"src='([\w.-]+\.png)'", inline, index)
    provenance = _body((folder / "provenance.html").read_text())
    provenance = provenance.replace('<p><a href="index.html">Back to the review</a></p>', "")
    provenance = provenance.replace("<h1>Provenance</h1>", '<h2 id="provenance">Provenance</h2>')
    index = index.replace('<a href="provenance.html">How the map was made</a>', '<a href="#provenance">How the map was made</a>')
    return index.replace("</body>", f"<section>{provenance}</section>\n</body>")


def write_review_file(smap: Any, robot: Any, out: str | Path, **options: Any) -> ReviewResult:
    """Write the one-file review ``out`` (``.html``); ``options`` as ``write_review``'s."""
    t0 = time.perf_counter()
    out = Path(out).expanduser()
    if out.suffix.lower() not in (".html", ".htm"):
        raise SmapError(f"a one-file review ends in .html, got {out.name!r}")
    if not out.parent.is_dir():
        raise SmapError(f"output file's folder does not exist: {out.parent}")
    if out.is_dir():
        raise SmapError(f"{out} is a folder: give a file name ending in .html")
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        res = write_review(smap, robot, tmp / "review", **options)
        part = tmp / out.name
        part.write_text(fold(res.folder))
        os.replace(part, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return ReviewResult(out, (out.name,), res.frames, time.perf_counter() - t0)
