"""``smap plan [MAP.h5] --cost joint:3 --q0 Q``: the paper's planner (Section IV-C).

With a map the steps are verified on it (the paper's, ``--verify map``, the default); with
``--verify certificate``, or with no map (``--robot R`` then names the robot), every step is
certified by the on-demand path certificate (``smap_core.certify``: every configuration within
Delta of the step is proven non-singular), so the whole robot can be planned on without a
fine map; the map, when given, is then a cache.

Prints one line per iteration and writes the iterates to ``--out`` (CSV or JSON by suffix).
Joint numbers (``joint:I``, ``--mask``) count the map's coordinates from 1, as the paper's
``q_3`` does.  ``--baseline`` also runs the manipulability-constrained descent (Fig. 4).
The measure column is det J* for a map of ``det J* = 0`` and sigma_min J* for one of
``rank J* < 6`` (a redundant arm; its baseline's threshold is on sqrt(det J* J*^T), and
its steps are checked against the map's boxes, as rank deficiency has no sign to change).
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

from smap_core.cli.common import parse_vector
from smap_core.errors import SmapError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="minimise a cost keeping a certified clearance Delta (paper eq. 23-27)")
    p.add_argument("map", nargs="?", help="map file (.h5); optional with --verify certificate (then give --robot)")
    p.add_argument("--q0", required=True, help="start configuration, comma-separated")
    p.add_argument("--cost", default="joint:3",
                   help="joint:I (minimise the I-th coordinate, counted from 1) or goal:Q1,Q2,... (default joint:3)")
    p.add_argument("--delta", type=float, default=0.03,
                   help="minimum certified clearance Delta [rad]: to the map and to the search box's faces (0.03)")
    p.add_argument("--beta-star", type=float, default=0.15, help="beta* of eq. 24 [rad] (0.15)")
    p.add_argument("--beta-min", type=float, default=0.001, help="smallest step [rad] (0.001)")
    p.add_argument("--beta-max", type=float, default=0.25, help="largest step [rad] (0.25)")
    p.add_argument("--mask", help="joints that may move, numbers from 1, comma-separated (default: all)")
    p.add_argument("--max-iter", type=int, default=200, help="iteration limit (200)")
    p.add_argument("--method", choices=("exact", "sphere"), default="exact",
                   help="distance d_s: exact box distance (default) or the paper's spheres")
    p.add_argument("--robot", help="robot preset or spec (default: the map's robot; required without a map)")
    p.add_argument("--verify", choices=("map", "certificate"),
                   help="how each step is verified: on the map (the paper's; default with a map) or by the path "
                        "certificate (default without a map)")
    p.add_argument("--budget", type=int, default=400, help="--verify certificate: boxes per step's certificate (400)")
    p.add_argument("--baseline", action="store_true", help="also run the manipulability-constrained baseline")
    p.add_argument("--threshold", type=float, help="baseline's manipulability threshold: |det J*|, or sqrt(det J* J*^T) for a "
                                                         "redundant arm (default 5%% of that at q0)")
    p.add_argument("--out", help="write the iterates to this .csv or .json file")
    p.set_defaults(func=run)


def _mask(text: str | None, n: int) -> list[int] | None:
    if text is None:
        return None
    values = parse_vector(text, "--mask")
    if values.size == 0:
        raise SmapError("--mask needs at least one joint number")
    return [int(v) for v in values]


def _check_options(args: argparse.Namespace) -> None:
    """Each numeric option by its own name: finite and in range (before the map is read)."""
    import math

    for name, value, low, strict in (("--delta", args.delta, 0.0, False), ("--beta-star", args.beta_star, 0.0, True),
                                     ("--beta-min", args.beta_min, 0.0, True), ("--beta-max", args.beta_max, 0.0, True),
                                     ("--threshold", args.threshold, 0.0, True)):
        if value is None:
            continue
        if not math.isfinite(value):
            raise SmapError(f"{name} must be a finite number, got {value}")
        if value < low or (strict and value == low):
            raise SmapError(f"{name} must be {'>' if strict else '>='} {low:g}, got {value:g}")
    if args.beta_min > args.beta_max:
        raise SmapError(f"--beta-min ({args.beta_min:g}) must not exceed --beta-max ({args.beta_max:g})")
    if args.max_iter < 1:
        raise SmapError(f"--max-iter must be at least 1, got {args.max_iter}")


def _print_run(name: str, notion: str, res) -> None:
    from smap_core.maps.measure import MEASURE, run_measure

    print(f"{name}: {res.message} after {res.nit} iterations")
    label = MEASURE[notion]
    print(f"  {'k':>3}  {'cost':>11}  {'d_s [rad]':>11}  {'c_s [rad]':>11}  {label:>12}  {'beta':>8}  q")
    clear = _clearances(res)
    measure = run_measure(res, notion)
    for k, q in enumerate(res.iterates):
        beta = f"{res.steps[k - 1]:.4g}" if k else "-"
        print(f"  {k:>3}  {res.costs[k]:>11.5g}  {res.distances[k]:>11.5g}  {clear[k]:>11.5g}  {measure[k]:>12.5g}  "
              f"{beta:>8}  [{', '.join(f'{v:.4f}' for v in q)}]")
    print("  (d_s: the paper's distance to the boxes; c_s: certified clearance, d_s capped by the search box's faces)")
    c = getattr(res, "certificate", None)
    if c is not None:
        print(f"  path certificate: {c.verdict}, margin {c.margin:g} rad: {c.message} ({c.boxes} boxes, "
              f"{1e3 * c.seconds:.0f} ms)")


def _clearances(res) -> np.ndarray:
    """The run's certified clearances (nan where the run has none)."""
    c = np.asarray(res.clearances, dtype=np.float64)
    return c if c.shape == (len(res.iterates),) else np.full(len(res.iterates), np.nan)


def run(args: argparse.Namespace) -> int:
    from smap_core.certify import plan
    from smap_core.cli.query import map_robot
    from smap_core.maps.measure import MEASURE, min_sigma_along
    from smap_core.maps.planner import compare_plans
    from smap_core.maps.smap import load_map
    from smap_core.robot.robot import load_robot

    _check_options(args)
    if args.out and not args.out.endswith((".csv", ".json")):
        raise SmapError(f"--out must end in .csv or .json, got {args.out!r}")
    if args.out and not os.path.isdir(os.path.dirname(args.out) or "."):
        raise SmapError(f"output folder {os.path.dirname(args.out)!r} does not exist")
    verify = args.verify or ("map" if args.map else "certificate")
    if args.budget < 0:
        raise SmapError(f"--budget must be >= 0 boxes, got {args.budget}")
    if args.map is None:
        if verify == "map":
            raise SmapError("--verify map needs a map file")
        if not args.robot:
            raise SmapError("without a map, --robot names the robot to plan for")
        smap, robot, why = None, load_robot(args.robot), ""
    else:
        smap = load_map(args.map)
        robot, why = map_robot(smap, args.robot)
    if verify == "certificate" and robot is None:
        raise SmapError(f"--verify certificate needs the robot: {why}")
    n = smap.n if smap is not None else robot.n
    joints = tuple(smap.joints) if smap is not None else tuple(robot.joint_names)
    q0 = parse_vector(args.q0, "--q0", n)
    mask = _mask(args.mask, n)
    options = dict(cost=args.cost, delta=args.delta, beta_star=args.beta_star, beta_min=args.beta_min,
                   beta_max=args.beta_max, mask=mask, max_iter=args.max_iter, method=args.method, verify=verify)
    if verify == "certificate":
        options["budget"] = args.budget
    if args.baseline and robot is None:
        raise SmapError(f"--baseline needs the robot: {why}")
    both = compare_plans(smap, robot, q0, baseline=args.baseline, threshold=args.threshold, planner=plan, **options)
    notion = smap.singularity if smap is not None else robot.singularity
    res = both.plan
    _print_run("S-Map planner" if verify == "map" else "certified planner", notion, res)
    if robot is None:
        print(f"  ({MEASURE[notion]} unavailable: {why})")
    runs = {"smap" if verify == "map" else "certified": res}
    if both.baseline is not None:
        base = both.baseline
        _print_run("manipulability baseline", notion, base)
        if both.crossings is None:
            print(f"  steps across the singular set: not checked ({both.note})")
        elif notion == "det":
            print(f"  steps across det J* = 0 (dense check): {both.n_crossings}")
        else:
            low = min_sigma_along(robot, base.iterates)
            print(f"  steps through the map's boxes (exact segment test): {both.n_crossings}; smallest sigma_min J* "
                  f"along the steps (dense check): {float(low.min()) if low.size else float('nan'):.4g}")
        runs["manipulability"] = base
    if args.out:
        _write(args.out, joints, runs)
        print(f"wrote {args.out}")
    return 0


def _write(path: str, joints: tuple[str, ...], runs: dict) -> None:
    from smap_core.maps.measure import sigma_mins

    if path.endswith(".json"):
        doc = {name: {"joints": list(joints), "iterates": r.iterates.tolist(), "costs": r.costs.tolist(),
                      "distances": [None if not np.isfinite(v) else float(v) for v in r.distances],
                      "dets": [None if not np.isfinite(v) else float(v) for v in r.dets],
                      "clearances": [None if not np.isfinite(v) else float(v) for v in _clearances(r)],
                      "sigma_mins": [None if not np.isfinite(v) else float(v) for v in sigma_mins(r)],
                      "steps": r.steps.tolist(), "nit": r.nit, "success": r.success, "status": r.status,
                      "message": r.message, "verify": r.verify, "margin": r.margin,
                      "certificate": None if r.certificate is None else
                      {"verdict": r.certificate.verdict, "margin": r.certificate.margin, "boxes": r.certificate.boxes,
                       "seconds": r.certificate.seconds, "message": r.certificate.message}}
               for name, r in runs.items()}
        with open(path, "w") as f:
            json.dump(doc, f, indent=1)
        return
    with open(path, "w") as f:
        # the clearance and sigma_min come last, so the columns of older files keep their places
        f.write(",".join(["run", "k", "cost", "distance", "det", "beta", *joints, "clearance", "sigma_min"]) + "\n")
        for name, r in runs.items():
            clear, sigma = _clearances(r), sigma_mins(r)
            for k, q in enumerate(r.iterates):
                beta = repr(float(r.steps[k - 1])) if k else ""
                f.write(",".join([name, str(k), repr(float(r.costs[k])), repr(float(r.distances[k])),
                                  repr(float(r.dets[k])), beta, *(repr(float(v)) for v in q),
                                  repr(float(clear[k])), repr(float(sigma[k]))]) + "\n")
