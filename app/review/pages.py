"""The review folder's two pages: ``index.html`` and ``provenance.html`` (plain HTML, no script of ours)."""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

import numpy as np

from smap_core.maps.measure import CROSSING, MANIPULABILITY
from smap_core.maps.merge import describe_refinements, refinements
from smap_core.maps.smap import SINGULARITY

_STYLE = ("body{font-family:system-ui,sans-serif;margin:1.2em auto;max-width:1200px;padding:0 1em;color:#222}"
          "iframe{width:100%;height:70vh;border:1px solid #ccc;border-radius:4px}"
          "img{max-width:100%;border:1px solid #eee}pre{background:#f6f6f6;padding:0.8em;overflow-x:auto}"
          "table{border-collapse:collapse}td,th{border:1px solid #ddd;padding:0.2em 0.6em;text-align:left}")


def write_pages(smap: Any, q0: np.ndarray, axes: tuple[int, int, int], half_thickness: float, res: Any, base: Any,
                cross: Any, figures: list[tuple[str, str]], map_name: str, folder: Path) -> None:
    """Write ``index.html`` (the playback, the figures, the planner's summary) and ``provenance.html`` into ``folder``."""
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
