"""``smap segment MAP.h5 --from A --to B``: does the straight motion A -> B touch the map?"""

from __future__ import annotations

import argparse

from smap_core.cli.common import parse_vector


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("segment", help="test a straight joint-space segment against a map")
    p.add_argument("map", help="map file (.h5)")
    p.add_argument("--from", dest="q_from", required=True, help="start configuration, comma-separated")
    p.add_argument("--to", dest="q_to", required=True, help="end configuration, comma-separated")
    p.add_argument("--method", choices=("exact", "paper", "both"), default="both",
                   help="exact slab test, the paper's eq. 20-22, or both (default)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from smap_core.maps.smap import load_map

    smap = load_map(args.map)
    a = parse_vector(args.q_from, "--from", smap.n)
    b = parse_vector(args.q_to, "--to", smap.n)
    print(f"map          {args.map}: {len(smap)} boxes")
    methods = ("exact", "paper") if args.method == "both" else (args.method,)
    for method in methods:
        hit = int(smap.segment_hit(a, b, method))
        what = "exact slab test" if method == "exact" else "paper eq. 20-22"
        if hit >= 0:
            print(f"{what:<16} INTERSECTS the map (box #{hit})")
        else:
            print(f"{what:<16} free: the segment meets no box")
    d = smap.distance([a, b])
    print(f"distance     from {d[0]:.6g} rad, to {d[1]:.6g} rad (exact)")
    return 0
