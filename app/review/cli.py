"""``smap-explorer review MAP --out DIR|FILE.html [--q0 Q] [--plan]``: the review folder, or one HTML
file (``--out`` ending in ``.html``: ``app.review.single_file``), from the command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from app.logic.maps import prepare
from app.review.single_file import write_review_file
from app.review.writer import write_review
from smap_core.cli.common import parse_vector
from smap_core.errors import SmapError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="smap-explorer review",
                                description="Write a static review of a map (a folder, or one HTML file): 3-D playback, figures, "
                                            "provenance.")
    p.add_argument("map", help="map file (.h5)")
    p.add_argument("--out", "-o", required=True,
                   help="output: FILE.html writes one file that opens from disk; otherwise a folder "
                        "(an existing one must be empty or a review)")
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
    try:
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
        one_file = Path(args.out).suffix.lower() in (".html", ".htm")
        write = write_review_file if one_file else write_review
        result = write(smap, robot, args.out, q0=q0, axes=axes, half_thickness=args.half_thickness,
                       plan=options, map_name=Path(args.map).name)
    except SmapError as exc:
        print(f"smap-explorer review: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    if one_file:
        print(f"wrote {result.folder} ({result.folder.stat().st_size / 1e6:.1f} MB, {result.frames} animation frames) "
              f"in {result.seconds:.1f} s; open it in a browser (file://)")
        return 0
    print(f"wrote {result.folder} ({', '.join(result.files)}; {result.frames} animation frames) in "
          f"{result.seconds:.1f} s; open scene.html from disk, or serve it: python -m http.server -d {result.folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
