"""``smap figure fig2|fig3|fig4 MAP.h5 --out FILE.png [--out FILE.svg]``: the paper's figures.

* ``fig2``: the map projected on joints ``--x`` and ``--y`` (numbers from 1).
* ``fig3``: slices; each ``--at "4=-0.4,5=0.1"`` is one slice (joint number = value),
  ``--half-thickness`` (default 0.03 rad).
* ``fig4``: the planner from ``--q0`` (``--cost``, ``--delta``... as ``smap plan``) on the
  slice through q0, beside the manipulability baseline, with det J* (sigma_min J* for a
  map of ``rank J* < 6``, a redundant arm) and the distance.

``--x``/``--y`` take any two of the map's coordinates (e.g. two of the six searched
joints of a 7-joint map); ``--at`` fixes any of the others.
"""

from __future__ import annotations

import argparse

from smap_core.cli.common import parse_vector
from smap_core.errors import SmapError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("figure", help="the paper's Fig. 2 (projection), Fig. 3 (slices), Fig. 4 (planner)")
    p.add_argument("kind", choices=("fig2", "fig3", "fig4"))
    p.add_argument("map", help="map file (.h5)")
    p.add_argument("--out", action="append", required=True, help="output .png or .svg (repeatable)")
    p.add_argument("--x", type=int, default=1, help="joint on the horizontal axis, from 1 (1)")
    p.add_argument("--y", type=int, default=2, help="joint on the vertical axis, from 1 (2)")
    p.add_argument("--at", action="append", default=[], help="fig3: one slice, 'J=V,J=V' (joint numbers from 1)")
    p.add_argument("--half-thickness", type=float, default=0.03, help="slice half thickness [rad] (0.03)")
    p.add_argument("--q0", help="fig4: start configuration")
    p.add_argument("--cost", default="joint:3", help="fig4: cost, as smap plan (joint:3)")
    p.add_argument("--delta", type=float, default=0.03)
    p.add_argument("--beta-star", type=float, default=0.15)
    p.add_argument("--beta-min", type=float, default=0.001)
    p.add_argument("--beta-max", type=float, default=0.25)
    p.add_argument("--mask", help="fig4: joints that may move, numbers from 1")
    p.add_argument("--threshold", type=float, help="fig4: baseline's manipulability threshold "
                                                         "(|det J*|, or sqrt(det J* J*^T) for a redundant arm)")
    p.add_argument("--robot", help="robot preset or spec (default: the map's robot)")
    p.set_defaults(func=run)


def _slice(text: str, n: int) -> dict[int, float]:
    out = {}
    for part in text.replace(";", ",").split(","):
        if not part.strip():
            continue
        key, sep, value = part.partition("=")
        try:
            j, v = int(key), float(value)
        except ValueError:
            raise SmapError(f"--at takes 'J=V,...' with joint numbers from 1, got {text!r}") from None
        if not sep or not 1 <= j <= n:
            raise SmapError(f"--at joint numbers are 1..{n}, got {text!r}")
        out[j - 1] = v
    return out


def _map_n(path: str) -> int:
    import h5py

    from smap_core.maps.smap import load_map

    try:
        with h5py.File(path, "r") as f:
            return int(f["search_lower"].shape[0])
    except (OSError, KeyError):
        load_map(path)  # raises the proper one-line error
        raise


def _read_slab(path: str, values: dict[int, float], half: float):
    import h5py

    from smap_core.maps.smap import SMap

    with h5py.File(path, "r") as f:
        lo, hi = f["search_lower"][()], f["search_upper"][()]
    for j, v in values.items():
        lo[j], hi[j] = max(lo[j], v - half), min(hi[j], v + half)
        if lo[j] > hi[j]:  # the slab misses the search box: an empty slice
            lo[j] = hi[j] = v
    return SMap.read_region(path, lo, hi)


def run(args: argparse.Namespace) -> int:
    from smap_core.maps import figures
    from smap_core.maps.smap import load_map

    x, y = args.x - 1, args.y - 1
    if args.kind == "fig3":
        if not args.at:
            raise SmapError("fig3 needs at least one --at slice")
        if args.half_thickness < 0:
            raise SmapError(f"--half-thickness must be >= 0, got {args.half_thickness}")
        # read only the chunks meeting each slab (docs/map-format.md), not the whole file
        n = _map_n(args.map)
        slices = [_slice(text, n) for text in args.at]
        maps = [_read_slab(args.map, values, args.half_thickness) for values in slices]
        fig = figures.slices_figure(maps, x, y, slices, half_thickness=args.half_thickness)
        for path in figures.save_figure(fig, args.out):
            print(f"wrote {path}")
        return 0
    smap = load_map(args.map)
    if args.kind == "fig2":
        fig = figures.projection_figure(smap, x, y)
    else:
        from smap_core.cli.plan import _mask
        from smap_core.cli.query import map_robot
        from smap_core.maps.measure import CROSSING
        from smap_core.maps.planner import compare_plans

        if args.q0 is None:
            raise SmapError("fig4 needs --q0")
        q0 = parse_vector(args.q0, "--q0", smap.n)
        robot, why = map_robot(smap, args.robot)
        mask = _mask(args.mask, smap.n)
        both = compare_plans(smap, robot, q0, threshold=args.threshold, cost=args.cost, delta=args.delta,
                             beta_star=args.beta_star, beta_min=args.beta_min, beta_max=args.beta_max, mask=mask)
        res, base, cross = both.plan, both.baseline, both.crossings
        if base is None:
            print(f"baseline skipped: {why}")
        fig = figures.plan_figure(smap, res, base, x=x, y=y, half_thickness=args.half_thickness, crossings=cross)
        print(f"S-Map planner: {res.message} after {res.nit} iterations, d_s = {res.distances[-1]:.4g}")
        if base is not None:
            what = CROSSING[smap.singularity].removeprefix("step ")
            print(f"baseline: {base.message} after {base.nit} iterations; {both.n_crossings} step(s) {what}")
    for path in figures.save_figure(fig, args.out):
        print(f"wrote {path}")
    return 0
