"""``smap segment MAP.h5 --from A --to B``: is the straight motion A -> B certified free?

Exit status: 0 free (meets no box and stays in the search box), 1 meets the map (a box,
by the exact test, or by eq. 20-22 with ``--method paper``), 3 leaves the search box
(nothing is certified outside it; the line says at which t and through which joint's
face), 2 bad input.  A segment that both meets the map and leaves the box gets 1.
"""

from __future__ import annotations

import argparse

from smap_core.cli.common import parse_vector

FREE, MEETS_MAP, LEAVES_BOX = 0, 1, 3
"""Exit statuses of ``smap segment`` (2 is bad input, as for every subcommand)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "segment", help="test a straight joint-space segment against a map (exit 0 free, 1 meets the map, "
                        "3 leaves the search box)",
        description="Test the straight segment A -> B against the map's boxes and its search box. Exit status: "
                    "0 free, 1 meets the map, 3 leaves the search box (nothing is certified outside it), "
                    "2 bad input.")
    p.add_argument("map", help="map file (.h5)")
    p.add_argument("--from", dest="q_from", required=True, help="start configuration, comma-separated")
    p.add_argument("--to", dest="q_to", required=True, help="end configuration, comma-separated")
    p.add_argument("--method", choices=("exact", "paper", "both"), default="both",
                   help="exact slab test, the paper's eq. 20-22, or both (default); the exit status follows "
                        "the exact test unless --method paper")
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
    decisive = checks["exact"] if "exact" in checks else check
    if int(decisive.hit) >= 0:
        return MEETS_MAP
    return LEAVES_BOX if leaves else FREE
