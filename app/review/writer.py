"""A review folder anyone can open: ``smap-explorer review MAP --out DIR [--q0 Q] [--plan]``.

``write_review`` builds, in a viser server of its own that no browser ever connects to, the
explorer's scene (the robot at q0, the slice of the map through q0 on three joints, and with
a plan the planner's and the baseline's iterates), records it with viser's scene serializer
(``server.get_scene_serializer()``; with a plan, the robot then follows the planner's
iterates and then the baseline's, ``insert_sleep`` between frames), and writes a folder::

    index.html        the review page: the 3-D playback (an iframe on viewer.html), the figures, links
    viewer.html       viser's own prebuilt client (viser/client/build/index.html, unchanged)
    scene.viser       the recording; the client plays it from ``viewer.html?playbackPath=scene.viser``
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

import argparse
import html
import json
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

MARK = "review.json"
FRAME_SECONDS = 0.15
"""Recording time between two planner iterates."""
VIEWER_SOURCE = "client/build/index.html"


@dataclass(frozen=True)
class ReviewResult:
    """What ``write_review`` wrote."""

    folder: Path
    files: tuple[str, ...]
    frames: int
    """Animation frames recorded (0 without a plan)."""
    seconds: float


def _viewer_html() -> Path:
    import viser

    path = Path(viser.__file__).parent / VIEWER_SOURCE
    if not path.is_file():
        from smap_core.errors import SmapError

        raise SmapError(f"viser's prebuilt client is missing ({path}): reinstall viser")
    return path


def _check_target(out: Path) -> None:
    from smap_core.errors import SmapError

    if not out.parent.is_dir():
        raise SmapError(f"output folder's parent does not exist: {out.parent}")
    if out.exists() and not out.is_dir():
        raise SmapError(f"{out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MARK).is_file():
        raise SmapError(f"{out} is not empty and is not a review folder: refusing to overwrite it")


def run_plans(smap: Any, robot: Any, q0: np.ndarray, options: dict) -> tuple[Any, Any, np.ndarray]:
    """The planner (``plan``) and the manipulability baseline from ``q0``; and the baseline's crossings."""
    from smap_core.maps.measure import crossings
    from smap_core.maps.planner import plan, plan_manipulability

    res = plan(smap, robot, q0, **options)
    base_opts = {k: options[k] for k in ("cost", "beta_min", "beta_max", "mask", "max_iter") if k in options}
    base = plan_manipulability(robot, q0, smap=smap, **base_opts)
    cross = crossings(robot, base.iterates, smap=smap)
    return res, base, cross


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
    from app.state import default_axes, start_configuration
    from smap_core.errors import SmapError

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
            from smap_core.maps.measure import crossings

            cross = crossings(robot, base.iterates, smap=smap)
    elif plan is not None:
        res, base, cross = run_plans(smap, robot, q0, plan)
    viewer = _viewer_html()
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        frames = _record(smap, robot, q0, axes, half_thickness, res, base, tmp / "scene.viser", visual)
        shutil.copyfile(viewer, tmp / "viewer.html")
        figures = _figures(smap, q0, axes, half_thickness, res, base, cross, tmp)
        _write_pages(smap, q0, axes, half_thickness, res, base, cross, figures, map_name, tmp)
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
    import contextlib
    import io

    import viser

    from app.map_view import MapView
    from app.robot_view import RobotView
    from app.slicing import SliceIndex, ViewFrame
    from app.state import SliceState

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
        from app.panels import BASELINE_COLOR, PLAN_COLOR

        if res is not None:
            view.set_plan("steps", res.iterates, PLAN_COLOR)
        if base is not None:
            view.set_plan("baseline", base.iterates, BASELINE_COLOR)
        rec = server.get_scene_serializer()
        frames = 0
        for run, color in ((res, PLAN_COLOR), (base, BASELINE_COLOR)):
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
        path.write_bytes(rec.serialize())
        return frames
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()


def _figures(smap: Any, q0: np.ndarray, axes: tuple[int, int, int], half_thickness: float, res: Any, base: Any,
             cross: Any, folder: Path) -> list[tuple[str, str]]:
    """The paper-style figures as PNG: (file, caption) each."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from smap_core.maps import figures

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
    import matplotlib.pyplot as plt

    plt.close("all")
    return out


_STYLE = ("body{font-family:system-ui,sans-serif;margin:1.2em auto;max-width:1200px;padding:0 1em;color:#222}"
          "iframe{width:100%;height:70vh;border:1px solid #ccc;border-radius:4px}"
          "img{max-width:100%;border:1px solid #eee}pre{background:#f6f6f6;padding:0.8em;overflow-x:auto}"
          "table{border-collapse:collapse}td,th{border:1px solid #ddd;padding:0.2em 0.6em;text-align:left}")


def _write_pages(smap: Any, q0: np.ndarray, axes: tuple[int, int, int], half_thickness: float, res: Any, base: Any,
                 cross: Any, figures: list[tuple[str, str]], map_name: str, folder: Path) -> None:
    from smap_core.maps.merge import describe_refinements, refinements
    from smap_core.maps.measure import CROSSING, MANIPULABILITY
    from smap_core.maps.smap import SINGULARITY

    e = html.escape
    title = f"smap review: {map_name or smap.robot} ({len(smap):,} boxes)"
    qtext = ", ".join(f"{smap.joints[i]} = {q0[i]:.4f}" for i in range(smap.n))
    plan_text = ""
    if res is not None:
        crossed = int(np.count_nonzero(cross)) if cross is not None else 0
        m = MANIPULABILITY[smap.singularity]
        what = CROSSING[smap.singularity].removeprefix("step ")
        plan_text = (f"<p><b>Planner</b> (blue): {res.nit} step(s), {e(str(res.status))} ({e(str(res.message))}), "
                     f"min distance {float(np.min(res.distances)):.4f} rad. "
                     + (f"<b>Baseline</b> (purple, {e(m)} constraint): {base.nit} step(s), "
                        f"{crossed} step(s) {e(what)}. " if base is not None else "")
                     + "The playback shows the robot following the planner, then the baseline.</p>")
    figs = "\n".join(f"<figure><img src='{e(f)}' alt='{e(c)}'><figcaption>{e(c)}</figcaption></figure>" for f, c in figures)
    (folder / "index.html").write_text(f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{e(title)}</title><style>{_STYLE}</style></head>
<body>
<h1>{e(title)}</h1>
<p>Robot <code>{e(smap.robot)}</code>, boxes enclosing <b>{e(SINGULARITY[smap.singularity])}</b>, criterion
<code>{e(smap.criterion)}</code>, epsilon {smap.epsilon:g} rad,
{len(refinements(smap))} refinement(s). <a href="provenance.html">How the map was made</a>.</p>
<p>3-D view (viser's client playing back <code>scene.viser</code>; drag to orbit): the robot at q0 and the slice
of the map on <b>{e(', '.join(smap.joints[a] for a in axes))}</b>, the other searched joints at q0's values
+- {half_thickness:g} rad. q0: {e(qtext)}.</p>
<iframe id="viewer" src="viewer.html?playbackPath=scene.viser" title="3-D playback"></iframe>
<p><a href="viewer.html?playbackPath=scene.viser">Open the 3-D view alone</a></p>
{plan_text}
<h2>Figures</h2>
{figs}
</body></html>
""")
    summary = "\n".join([smap.summary(), *describe_refinements(smap)])
    rows = "".join(f"<tr><td>{e(str(k))}</td><td>{e(_short(v))}</td></tr>" for k, v in sorted(smap.stats.items())
                   if k != "refinements")
    refs = "".join(f"<li><pre>{e(json.dumps(r, indent=1))}</pre></li>" for r in refinements(smap))
    spec = smap.robot_spec or {}
    spec_rows = "".join(f"<tr><td>{e(k)}</td><td>{e(_short(v))}</td></tr>" for k, v in sorted(spec.items()))
    (folder / "provenance.html").write_text(f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Provenance: {e(title)}</title><style>{_STYLE}</style></head>
<body>
<h1>Provenance</h1>
<p><a href="index.html">Back to the review</a></p>
<h2><code>smap info</code></h2>
<pre>{e(summary)}</pre>
<h2>Refinements</h2>
{'<ol>' + refs + '</ol>' if refs else '<p>None: the map is one computation.</p>'}
<h2>Computation statistics</h2>
<table>{rows}</table>
<h2>Embedded robot spec</h2>
{'<table>' + spec_rows + '</table>' if spec_rows else '<p>None embedded.</p>'}
</body></html>
""")


def _short(value: Any, limit: int = 300) -> str:
    text = np.array2string(value, threshold=20) if isinstance(value, np.ndarray) else str(value)
    return text if len(text) <= limit else text[:limit] + f"... ({len(text):,} characters)"


# --------------------------------------------------------------------------- command line


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="smap-explorer review",
                                description="Write a static review folder of a map: 3-D playback, figures, provenance.")
    p.add_argument("map", help="map file (.h5)")
    p.add_argument("--out", "-o", required=True, help="output folder (an existing one must be empty or a review)")
    p.add_argument("--q0", help="robot configuration and slice values, comma-separated (default: the explorer's start)")
    p.add_argument("--axes", default=None, help="the slice's three joints, numbers from 1 (default: the explorer's)")
    p.add_argument("--half-thickness", type=float, default=0.03, help="slice half thickness [rad] (0.03)")
    p.add_argument("--plan", action="store_true", help="run the planner and the manipulability baseline from q0, animated")
    p.add_argument("--cost", default="joint:3", help="planner cost, as smap plan (joint:3)")
    p.add_argument("--mask", help="joints the planner may move, numbers from 1 (default all)")
    p.add_argument("--delta", type=float, default=0.03, help="planner Delta [rad] (0.03)")
    p.add_argument("--robot", default=None, help="robot preset or spec (default: the map's robot)")
    return p


def main(argv: list[str] | None = None) -> int:
    """``smap-explorer review ...``: one line and status 2 on bad input."""
    args = build_parser().parse_args(argv)
    from smap_core.cli.common import parse_vector
    from smap_core.errors import SmapError

    try:
        from app.__main__ import prepare

        entry, robot = prepare(args.map, args.robot)
        smap = entry.smap
        q0 = parse_vector(args.q0, "--q0", smap.n) if args.q0 else None
        axes = None
        if args.axes:
            axes = tuple(int(v) - 1 for v in parse_vector(args.axes, "--axes", 3))
        options = None
        if args.plan:
            mask = None
            if args.mask:
                mask = np.zeros(smap.n, dtype=bool)
                idx = [int(v) - 1 for v in parse_vector(args.mask, "--mask")]
                if not idx or any(not 0 <= i < smap.n for i in idx):
                    raise SmapError(f"--mask takes joint numbers 1..{smap.n}")
                mask[idx] = True
            options = {"cost": args.cost, "delta": args.delta, "mask": mask}
        result = write_review(smap, robot, args.out, q0=q0, axes=axes, half_thickness=args.half_thickness,
                              plan=options, map_name=Path(args.map).name)
    except SmapError as exc:
        print(f"smap-explorer review: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    print(f"wrote {result.folder} ({', '.join(result.files)}; {result.frames} animation frames) in "
          f"{result.seconds:.1f} s; serve it with: python -m http.server -d {result.folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
