"""``smap query MAP.h5 --q Q``: distance to the map (exact and sphere), nearest box, det J*."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from smap_core.cli.common import parse_vector
from smap_core.errors import SmapError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("query", help="distance of a configuration to a map, nearest box, det J*")
    p.add_argument("map", help="map file (.h5)")
    p.add_argument("--q", required=True, help="configuration, comma-separated, one value per map coordinate")
    p.add_argument("--robot", help="robot preset or spec for det J* (default: the map's robot)")
    p.set_defaults(func=run)


def map_robot(smap: Any, name: str | None) -> tuple[Any, str]:
    """The robot for det J*: ``name`` or the map's own; (None, why) when unavailable.

    A robot whose digest differs from the map's is a ``SmapError``.
    """
    from smap_core.robot.robot import load_robot

    target = name or smap.robot
    if not target or target == "synthetic":
        return None, "the map names no robot"
    try:
        robot = load_robot(target)
    except SmapError as exc:
        if name:
            raise
        return None, str(exc).splitlines()[0]
    except Exception as exc:  # a map made elsewhere may name a spec path that is not here
        if name:
            raise SmapError(f"cannot load robot {target!r}: {exc}".splitlines()[0]) from exc
        return None, f"cannot load robot {target!r}"
    if smap.robot_digest and robot.digest != smap.robot_digest:
        raise SmapError(f"robot {target!r} (digest {robot.digest[:12]}...) is not the map's robot "
                        f"(digest {smap.robot_digest[:12]}...)")
    return robot, ""


def run(args: argparse.Namespace) -> int:
    from smap_core.maps.smap import load_map

    smap = load_map(args.map)
    q = parse_vector(args.q, "--q", smap.n)
    d_exact, h = smap.distance_and_gradient(q, "exact")
    d_sphere = float(smap.distance(q, "sphere"))
    i = int(smap.nearest(q))
    print(f"map          {args.map}: {len(smap)} boxes over {', '.join(smap.joints)}")
    print(f"q            [{', '.join(f'{v:.6g}' for v in q)}]")
    if i < 0:
        print("map is empty: no singular box")
        return 0
    inside = float(d_exact) <= 0
    print(f"inside       {'yes' if inside else 'no'}")
    print(f"distance     exact {float(d_exact):.6g} rad   sphere (eq. 18-19) {d_sphere:.6g} rad")
    print(f"gradient h   [{', '.join(f'{v:.4g}' for v in h)}]")
    status = ("undecided at epsilon", "heuristic", "proven singular")[int(smap.status[i])]
    print(f"nearest box  #{i} ({status})")
    for j, name in enumerate(smap.joints):
        print(f"  {name:<16} [{smap.lower[i, j]:.6f}, {smap.upper[i, j]:.6f}]")
    robot, why = map_robot(smap, args.robot)
    if robot is None:
        print(f"det J*       unavailable: {why}", file=sys.stdout)
    else:
        det = float(robot.det_generalized_jacobian(q))
        print(f"det J*       {det:.6e}   (manipulability {abs(det):.6e})")
    return 0
