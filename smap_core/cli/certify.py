"""``smap certify ROBOT --at Q | --configs FILE.csv | --path FILE.csv --margin R [--map MAP]``:
certificates computed where they are asked (``smap_core.certify``), no map needed.

* ``--at Q``: the certified interval ``[r_lo, r_hi]`` of the distance from ``Q`` to the
  nearest singular configuration; the proof stops once ``r_lo`` reaches
  ``certify.ball.ENOUGH`` of the float distance to the nearest sign change (``--full``:
  it spends the whole budget).
* ``--configs FILE.csv``: the same for every row (a header names the robot's joints, in any
  order; one configuration per row).
* ``--path FILE.csv --margin R``: the verdict on the polyline through the rows: free with
  margin R, crosses (a proven singular configuration, its segment and t), or undecided.

Exit status: 0 for ``--at``/``--configs`` and for a free path; 4 a path that crosses the
singular set; 5 an undecided path (the proof ran out of budget, or the path leaves the
joint limits); 2 bad input (one line). ``--json``: one object per configuration (one per
line), or one object for the path.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from smap_core.cli.common import parse_vector
from smap_core.errors import SmapError

FREE, CROSSES, UNDECIDED = 0, 4, 5
"""Exit statuses of ``smap certify --path`` (2 is bad input, as for every subcommand)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "certify", help="certified clearance at configurations, or a certified path verdict (no map needed)",
        description="Certificates where they are asked: the certified distance interval [r_lo, r_hi] to the nearest "
                    "singular configuration, or the verdict on a path. Exit status: 0 configurations and free paths, "
                    f"{CROSSES} a path that crosses the singular set, {UNDECIDED} an undecided path, 2 bad input.")
    p.add_argument("robot", help="robot preset (spatial6, spatial7, planar3) or spec .toml")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--at", help="one configuration, comma-separated (all the robot's free joints)")
    what.add_argument("--configs", help="CSV file: a header of joint names, one configuration per row")
    what.add_argument("--path", help="CSV file: a header of joint names, one waypoint per row")
    p.add_argument("--margin", help="--path: the tube's radius [rad], a positive number")
    p.add_argument("--map", help="a map of this robot (.h5), used as a cache: its certified clearance counts")
    p.add_argument("--budget", type=int, help="boxes the proof may try (default: the library's)")
    p.add_argument("--full", action="store_true",
                   help="--at/--configs: spend the whole budget (a larger r_lo, slower) instead of stopping once r_lo "
                        "reaches a fraction of the float distance to the nearest sign change")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def read_rows(path: str, joints: tuple[str, ...]) -> np.ndarray:
    """The CSV file's rows as configurations ``(m, n)`` in the robot's joint order; a bad
    header or row is a one-line ``SmapError`` naming the line."""
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except UnicodeDecodeError:
        raise SmapError(f"{path}: not a text CSV file") from None
    numbered = [(k + 1, line) for k, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
    if not numbered:
        raise SmapError(f"{path}: empty file (expected a header of joint names: {','.join(joints)})")
    head_no, head = numbered[0]
    names = [c.strip() for c in head.split(",")]
    missing = [j for j in joints if j not in names]
    extra = [c for c in names if c not in joints]
    if missing or extra or len(names) != len(set(names)):
        why = f"missing {', '.join(missing)}" if missing else (f"unknown column {extra[0]!r}" if extra else "a repeated column")
        raise SmapError(f"{path} line {head_no}: the header must name the joints {','.join(joints)} ({why})")
    order = [names.index(j) for j in joints]
    rows = []
    for no, line in numbered[1:]:
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != len(names):
            raise SmapError(f"{path} line {no}: expected {len(names)} values, got {len(cells)}")
        try:
            values = [float(c) for c in cells]
        except ValueError:
            raise SmapError(f"{path} line {no}: not a number in {line.strip()!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise SmapError(f"{path} line {no}: NaN or infinite value")
        rows.append([values[i] for i in order])
    if not rows:
        raise SmapError(f"{path}: no configuration after the header")
    return np.array(rows, dtype=np.float64)


def _margin(text: str | None) -> float:
    if text is None:
        raise SmapError("--path needs --margin R (the tube's radius in rad)")
    try:
        m = float(text)
    except ValueError:
        raise SmapError(f"--margin must be a positive number of radians, got {text!r}") from None
    if not (math.isfinite(m) and m > 0):
        raise SmapError(f"--margin must be a positive number of radians, got {text!r}")
    return m


def _num(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def run(args: argparse.Namespace) -> int:
    from smap_core.certify import certify_clearance, certify_path
    from smap_core.certify.ball import ENOUGH
    from smap_core.certify.common import check_map, warm
    from smap_core.robot.robot import load_robot

    robot = load_robot(args.robot)
    if args.budget is not None and args.budget < 0:
        raise SmapError(f"--budget must be >= 0 boxes, got {args.budget}")
    margin = _margin(args.margin) if args.path else None
    if args.margin is not None and not args.path:
        raise SmapError("--margin belongs to --path")
    if args.full and args.path:
        raise SmapError("--full belongs to --at and --configs")
    if args.at is not None:
        configs = parse_vector(args.at, "--at", robot.n)[None]
    else:
        configs = read_rows(args.configs or args.path, robot.joint_names)
    smap = None
    if args.map:
        from smap_core.maps.smap import load_map

        smap = load_map(args.map)
        check_map(robot, smap)
    warm(robot, smap, index=bool(args.path))  # start-up, not the proofs' time (a path's map check uses the index)
    if args.path:
        if len(configs) < 2:
            raise SmapError(f"{args.path}: a path needs at least 2 waypoints, got {len(configs)}")
        c = certify_path(robot, configs, margin=margin, smap=smap, budget=args.budget)
        if args.json:
            print(json.dumps({"verdict": c.verdict, "margin": c.margin, "segment": c.segment, "t": _num(c.t),
                              "seconds": c.seconds, "boxes": c.boxes, "message": c.message,
                              "witness": None if c.witness is None else [w.tolist() for w in c.witness]}))
        else:
            print(f"path         {args.path}: {len(configs)} waypoints, margin {margin:g} rad")
            print(f"verdict      {c.verdict.upper()}: {c.message}")
            print(f"proof        {c.boxes} boxes, {1e3 * c.seconds:.1f} ms")
        return {"free": FREE, "crosses": CROSSES}.get(c.verdict, UNDECIDED)
    for q in configs:
        c = certify_clearance(robot, q, smap=smap, budget=args.budget, enough=None if args.full else ENOUGH)
        if args.json:
            print(json.dumps({"q": q.tolist(), "r_lo": c.r_lo, "r_hi": _num(c.r_hi), "inside": c.inside,
                              "seconds": c.seconds, "boxes": c.boxes, "source": c.source, "message": c.message}))
        elif args.at is not None:
            print(f"q            [{', '.join(f'{v:.6g}' for v in q)}]")
            print(f"r_lo         {c.r_lo:.6g} rad certified ({c.source})" if c.inside else
                  f"r_lo         0 rad: {c.message}")
            print(f"r_hi         {'none' if c.r_hi is None else f'{c.r_hi:.6g} rad (a proven singular configuration)'}")
            print(f"proof        {c.boxes} boxes, {1e3 * c.seconds:.1f} ms")
        else:
            hi = "none" if c.r_hi is None else f"{c.r_hi:.6g}"
            print(f"r_lo {c.r_lo:.6g}  r_hi {hi}  {1e3 * c.seconds:.1f} ms  [{', '.join(f'{v:.6g}' for v in q)}]"
                  + ("" if c.inside else "  (outside the joint limits: nothing certified)"))
    return 0
