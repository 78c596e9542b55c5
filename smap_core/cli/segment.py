"""``smap segment MAP.h5 --from A --to B``: is the straight motion A -> B certified free?

Exit status: 0 when the segment stays in the map's search box -- the output says whether
it is free or INTERSECTS the map (status 0 for both, as smap segment always did); 3 when it
leaves the search box, where nothing is certified (the line says at which t and through
which joint's face), whether or not it also meets a box; 2 for bad input.
"""

from __future__ import annotations

import argparse

from smap_core.cli.common import parse_vector

IN_BOX, LEAVES_BOX = 0, 3
"""Exit statuses of ``smap segment``: tested in the search box (free or not: see the output), leaves it.
2 is bad input, as for every subcommand."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "segment", help="test a straight joint-space segment against a map (exit 3: it leaves the search box)",
        description="Test the straight segment A -> B against the map's boxes and its search box. Exit status: "
                    "0 the segment stays in the search box (the output says free or INTERSECTS), 3 it leaves "
                    "the search box (nothing is certified outside it), 2 bad input.")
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
    methods = ("exact", "paper") if args.method == "both" else (args.method,)
    checks = {method: smap.segment_check(a, b, method) for method in methods}
    c = smap.certified_clearance([a, b])
    lines = [f"map          {args.map}: {len(smap)} boxes"]
    leaves = bool(checks[methods[0]].leaves)
    for method, check in checks.items():
        what = "exact slab test" if method == "exact" else "paper eq. 20-22"
        hit = int(check.hit)
        if hit >= 0:
            lines.append(f"{what:<16} INTERSECTS the map (box #{hit})")
        elif leaves:
            lines.append(f"{what:<16} meets no box inside the search box")
        else:
            lines.append(f"{what:<16} free: the segment meets no box and stays in the search box")
    check = checks[methods[0]]
    if leaves:
        t = float(check.t_leave)
        face = smap.describe_face(int(check.leave_axis), int(check.leave_side))
        start = " (the start already lies outside)" if t == 0.0 else ""
        lines.append(f"search box   LEAVES the search box at t = {t:.6g} through the {face}{start}: "
                     "nothing is certified there")
    d = smap.distance([a, b])
    lines.append(f"distance     from {d[0]:.6g} rad, to {d[1]:.6g} rad (exact, to the boxes only)")
    ends = []
    for k, label in enumerate(("from", "to")):
        ends.append(f"{label} {'0 (outside the search box: nothing is certified)' if c.outside[k] else f'{c.value[k]:.6g} rad'}")
    lines.append(f"clearance    certified, {', '.join(ends)}")
    print("\n".join(lines))
    return LEAVES_BOX if leaves else IN_BOX
