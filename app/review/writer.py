"""A review folder anyone can open: ``smap-explorer review MAP --out DIR [--q0 Q] [--plan]``.

``write_review`` builds, in a viser server of its own that no browser ever connects to, the
explorer's scene (the robot at q0, the slice of the map through q0 on three joints, and with
a plan the planner's and the baseline's iterates), records it with viser's scene serializer
(``server.get_scene_serializer()``; with a plan, the robot then follows the planner's
iterates and then the baseline's, ``insert_sleep`` between frames), and writes a folder::

    index.html        the review page: the 3-D playback (an iframe on viewer.html), the figures, links
    viewer.html       viser's own prebuilt client (viser/client/build/index.html, unchanged)
    scene.viser       the recording; the client plays it from ``viewer.html?playbackPath=scene.viser``
    scene.html        viser's client with the recording embedded (``StateSerializer.as_html``): opens from disk
    fig2.png ...      the paper-style figures (smap_core.maps.figures): projection, slice, plan
    provenance.html   how the map was made (``smap info``'s lines, refinements, stats)
    review.json       what the folder holds (and the mark that it is a review folder)

In viser 1.1.1 the client reads ``?playbackPath=URL`` (client/src/App.tsx: the message source
becomes ``file_playback``) and fetches the zstd-compressed msgpack recording from that URL, so
the folder needs nothing but a static HTTP server (``python -m http.server -d DIR``): no smap
or viser process runs.  (A ``file://`` page cannot fetch the recording: browsers refuse it.)
The folder is written beside its final place and renamed into it, so a failure leaves
nothing half-written.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser

from app.logic.configuration import start_configuration
from app.logic.plans import compare_plans
from app.logic.slice_state import SliceState, default_axes
from app.logic.slicing import SliceIndex, ViewFrame
from app.review.pages import write_pages
from app.scene.map_view import MapView
from app.scene.robot_view import RobotView
from smap_core.errors import SmapError
from smap_core.maps import figures
from smap_core.maps.measure import crossings
from smap_core.maps.palette import BASELINE_RGB, PLAN_RGB

MARK = "review.json"
FRAME_SECONDS = 0.15
"""Recording time between two planner iterates."""
VIEWER_SOURCE = "client/build/index.html"
SCENE_HTML = "scene.html"
"""viser's client with the recording embedded (opens from disk; ``app.review.single_file`` inlines it)."""


@dataclass(frozen=True)
class ReviewResult:
    """What ``write_review`` wrote."""

    folder: Path
    files: tuple[str, ...]
    frames: int
    """Animation frames recorded (0 without a plan)."""
    seconds: float


def _viewer_html() -> Path:
    path = Path(viser.__file__).parent / VIEWER_SOURCE
    if not path.is_file():
        raise SmapError(f"viser's prebuilt client is missing ({path}): reinstall viser")
    return path


def embedded_viewer(recording: bytes) -> str:
    """viser's client page with ``recording`` embedded, as ``StateSerializer.as_html`` writes it
    (viser 1.1.1: the base64 recording in ``window.__VISER_EMBED_DATA__``, read by client/src/App.tsx),
    from bytes already serialized (``as_html`` would compress the scene a second time)."""
    page = _viewer_html().read_text()
    inject = (f'<script>window.__VISER_EMBED_DATA__="{base64.b64encode(recording).decode("ascii")}";'
              "window.__VISER_EMBED_CONFIG__={darkMode:false};</script>")
    head_end = page.index("</head>")
    return page[:head_end] + inject + page[head_end:]


def _check_target(out: Path) -> None:
    if not out.parent.is_dir():
        raise SmapError(f"output folder's parent does not exist: {out.parent}")
    if out.exists() and not out.is_dir():
        raise SmapError(f"{out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MARK).is_file():
        raise SmapError(f"{out} is not empty and is not a review folder: refusing to overwrite it")


def write_review(smap: Any, robot: Any, out: str | Path, *, q0: Any = None, axes: tuple[int, int, int] | None = None,
                 half_thickness: float = 0.03, plan: dict | None = None, plans: tuple[Any, Any] | None = None,
                 map_name: str = "", visual: bool = False) -> ReviewResult:
    """Write the review folder ``out`` for ``smap`` (see the module docstring).

    ``q0`` (n,): the robot's configuration and the slice's values (default: the explorer's
    start configuration); ``axes``: the slice's three coordinates (default the explorer's);
    ``plan``: planner keywords (``cost``, ``delta``, ``mask`` ...) to run the planner and the
    baseline from q0, or ``plans = (result, baseline)`` already run (the explorer's).
    ``SmapError`` (one line) on bad input; nothing is left behind on failure.
    """
    t0 = time.perf_counter()
    out = Path(out).expanduser()
    _check_target(out)
    n = smap.n
    q0 = start_configuration(robot, smap) if q0 is None else np.asarray(q0, dtype=np.float64).reshape(-1)
    if q0.shape != (n,) or not np.all(np.isfinite(q0)):
        raise SmapError(f"q0 must be {n} finite numbers (joints {', '.join(smap.joints)})")
    axes = default_axes(smap, n) if axes is None else tuple(int(a) for a in axes)
    if len(axes) != 3 or len(set(axes)) != 3 or not all(0 <= a < n for a in axes):
        raise SmapError(f"axes must be three distinct coordinates 0..{n - 1}, got {axes}")
    if not (np.isfinite(half_thickness) and half_thickness >= 0):
        raise SmapError(f"half-thickness must be >= 0, got {half_thickness}")
    res = base = cross = None
    if plans is not None:
        res, base = plans
        if base is not None and len(base.iterates) > 1:
            cross = crossings(robot, base.iterates, smap=smap)
    elif plan is not None:
        runs = compare_plans(smap, robot, q0, plan)
        res, base, cross = runs.result, runs.baseline, runs.crossings
    viewer = _viewer_html()
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        frames = _record(smap, robot, q0, axes, half_thickness, res, base, tmp / "scene.viser", visual)
        shutil.copyfile(viewer, tmp / "viewer.html")
        figures = _figures(smap, q0, axes, half_thickness, res, base, cross, tmp)
        write_pages(smap, q0, axes, half_thickness, res, base, cross, figures, map_name, tmp)
        files = tuple(sorted(p.name for p in tmp.iterdir()))
        (tmp / MARK).write_text(json.dumps({
            "map": map_name, "boxes": len(smap), "q0": [float(x) for x in q0], "axes": list(axes),
            "half_thickness": float(half_thickness), "plan": res is not None, "frames": frames,
            "files": list(files), "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }, indent=1))
        tmp.chmod(0o755)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            out.rename(old / "review")
            tmp.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ReviewResult(out, tuple(sorted(files + (MARK,))), frames, time.perf_counter() - t0)


def _record(smap: Any, robot: Any, q0: np.ndarray, axes: tuple[int, int, int], half_thickness: float,
            res: Any, base: Any, path: Path, visual: bool) -> int:
    """Build the scene in a private viser server and write its recording; returns the frames."""
    with contextlib.redirect_stdout(io.StringIO()):  # viser prints its address banner: no one connects here
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        server.initial_camera.position = (0.1, -2.7, 1.8)  # as the explorer: robot left, map view right
        server.initial_camera.look_at = (1.25, 0.0, 0.45)
        server.scene.add_grid("/grid", width=6.0, height=6.0, position=(0.8, 0.0, -0.6), cell_color=(220, 220, 225),
                              section_color=(190, 190, 200))
        robot_view = RobotView(server, robot, visual=visual)
        robot_view.set_configuration(q0)
        view = MapView(server)
        view.set_frame(ViewFrame.of(smap.search_lower, smap.search_upper, axes),
                       tuple(robot.joint_names[a] for a in axes))  # type: ignore[arg-type]
        state = SliceState(axes, q0.copy(), half_thickness)
        coords, values = state.fixed(smap.searched)
        view.show_slice(SliceIndex.build(smap.lower, smap.upper), smap.status, coords, values, half_thickness)
        view.set_marker(q0, True)
        if res is not None:
            view.set_plan("steps", res.iterates, PLAN_RGB)
        if base is not None:
            view.set_plan("baseline", base.iterates, BASELINE_RGB)
        rec = server.get_scene_serializer()
        frames = 0
        for run, color in ((res, PLAN_RGB), (base, BASELINE_RGB)):
            if run is None:
                continue
            head = server.scene.add_icosphere("/map/plan/head", radius=0.03, color=color, subdivisions=2)
            for q in run.iterates:
                robot_view.set_configuration(q)
                head.position = view.frame.point(q)
                view.set_marker(q, state.contains(q, smap.searched))
                rec.insert_sleep(FRAME_SECONDS)
                frames += 1
            rec.insert_sleep(4 * FRAME_SECONDS)
            head.remove()
        if frames:
            robot_view.set_configuration(q0)
            view.set_marker(q0, True)
            rec.insert_sleep(FRAME_SECONDS)
        data = rec.serialize()
        path.write_bytes(data)
        (path.parent / SCENE_HTML).write_text(embedded_viewer(data))
        return frames
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()


def _figures(smap: Any, q0: np.ndarray, axes: tuple[int, int, int], half_thickness: float, res: Any, base: Any,
             cross: Any, folder: Path) -> list[tuple[str, str]]:
    """The paper-style figures as PNG: (file, caption) each."""
    import matplotlib  # lazy: matplotlib (about a second) loads on the first review, not at the explorer's start

    matplotlib.use("Agg", force=False)
    x, y = axes[0], axes[1]
    out = []
    fig = figures.projection_figure(smap, x, y)
    figures.save_figure(fig, [folder / "fig2.png"])
    out.append(("fig2.png", f"Fig. 2: the map projected on {smap.joints[x]} and {smap.joints[y]}"))
    vals = {int(j): float(q0[j]) for j in range(smap.n) if j not in (x, y) and smap.searched[j]}
    fig = figures.slices_figure(smap, x, y, [vals], half_thickness=half_thickness)
    figures.save_figure(fig, [folder / "fig3.png"])
    out.append(("fig3.png", f"Fig. 3: the slice through q0 (+-{half_thickness:g} rad) on {smap.joints[x]} and {smap.joints[y]}"))
    if res is not None:
        fig = figures.plan_figure(smap, res, base, x=x, y=y, half_thickness=half_thickness, crossings=cross)
        figures.save_figure(fig, [folder / "fig4.png"])
        out.append(("fig4.png", "Fig. 4: the S-Map planner against the manipulability baseline from q0"))
    import matplotlib.pyplot as plt  # lazy: as above

    plt.close("all")
    return out
