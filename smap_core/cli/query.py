"""``smap query MAP.h5 --q Q``: certified clearance, distance to the map (exact and sphere), nearest box, det J*.

For a map of ``rank J* < 6`` (a redundant arm) the last line is sigma_min J* and the
manipulability sqrt(det J* J*^T) instead of det J* (``smap_core.cli.common.measure_line``).

Exit status: 0 for a configuration in the map's search box (certified clearance printed,
0 inside a box), 3 for one outside the search box ("outside the search box: nothing is
certified", clearance 0), 2 for bad input (one line on stderr, nothing on stdout).
"""

from __future__ import annotations

import argparse
from typing import Any

from smap_core.cli.common import measure_line, parse_vector

OUTSIDE_STATUS = 3
"""Exit status of ``smap query`` for a configuration outside the search box (also ``smap segment``'s)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "query", help="certified clearance and distance of a configuration to a map, nearest box, det J*",
        description="Certified clearance (distance to the boxes and to the search box's faces over the searched "
                    "joints), the paper's distance to the boxes (exact and eq. 18-19), the nearest box and det J*. "
                    "Exit status: 0 in the search box, 3 outside it (nothing is certified there), 2 bad input.")
    p.add_argument("map", help="map file (.h5)")
    p.add_argument("--q", required=True, help="configuration, comma-separated, one value per map coordinate")
    p.add_argument("--robot", help="robot preset or spec for det J* (default: the map's robot, "
                                   "else the spec embedded in the map)")
    p.set_defaults(func=run)


def map_robot(smap: Any, name: str | None) -> tuple[Any, str]:
    """The robot for det J*: ``name`` or the map's own (by name, else its embedded spec).

    Returns ``(robot, note)`` or ``(None, why)``; a ``name`` that does not load or whose
    digest differs from the map's is a ``SmapError`` (``smap_core.maps.robot_spec.map_robot``).
    """
    from smap_core.maps.robot_spec import map_robot as _map_robot

    return _map_robot(smap, name)


def clearance_line(smap: Any, c: Any, q: Any) -> str:
    """The ``clearance`` line of the query output for one configuration's ``Clearance``."""
    axis, side = int(c.face_axis), int(c.face_side)
    if bool(c.outside):
        value = q[axis]
        where = f"{smap.joints[axis]} = {value:.6g} is {'above' if side > 0 else 'below'} its search range " \
                f"[{smap.search_lower[axis]:.6g}, {smap.search_upper[axis]:.6g}]"
        return f"clearance    0 rad: outside the search box: nothing is certified ({where})"
    bound = "the map" if str(c.bound) == "map" else f"the search box's {smap.describe_face(axis, side)}"
    return f"clearance    {float(c.value):.6g} rad certified (bounded by {bound})"


def run(args: argparse.Namespace) -> int:
    from smap_core.maps.smap import load_map

    smap = load_map(args.map)
    q = parse_vector(args.q, "--q", smap.n)
    # everything that can fail comes before the first line of output
    robot, why = map_robot(smap, args.robot)
    c = smap.certified_clearance(q)
    d_exact, h = smap.distance_and_gradient(q, "exact")
    d_sphere = float(smap.distance(q, "sphere"))
    i = int(smap.nearest(q))
    measure = measure_line(robot, q) if robot is not None else ""
    lines = [f"map          {args.map}: {len(smap)} boxes over {', '.join(smap.joints)}",
             f"q            [{', '.join(f'{v:.6g}' for v in q)}]"]
    lines.append(clearance_line(smap, c, q))
    if i < 0:
        lines.append("map is empty: no singular box")
    else:
        inside = float(d_exact) <= 0
        lines.append(f"inside       {'yes' if inside else 'no'}")
        lines.append(f"distance     exact {float(d_exact):.6g} rad   sphere (eq. 18-19) {d_sphere:.6g} rad   "
                     "(to the boxes only; the paper's)")
        lines.append(f"gradient h   [{', '.join(f'{v:.4g}' for v in h)}]")
        status = ("undecided at epsilon", "heuristic", "proven singular")[int(smap.status[i])]
        lines.append(f"nearest box  #{i} ({status})")
        for j, name in enumerate(smap.joints):
            lines.append(f"  {name:<16} [{smap.lower[i, j]:.6f}, {smap.upper[i, j]:.6f}]")
        if robot is None:
            from smap_core.maps.measure import MEASURE

            lines.append(f"{MEASURE[smap.singularity]:<12} unavailable: {why}")
        else:
            lines.append(measure)
            if why:
                lines.append(f"robot        {why}")
    print("\n".join(lines))
    return OUTSIDE_STATUS if bool(c.outside) else 0
