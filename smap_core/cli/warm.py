"""``smap warm``: compile the engine's and the queries' kernels into numba's on-disk cache.

The package ships its kernels compiled for x86-64-v3 hosts (``smap_core._kernel_cache``),
so on those a fresh install needs no such step. Elsewhere (another CPU family, Python or
numba) run it once after an install: the first ``smap compute`` then loads the compiled
kernels instead of compiling them (tens of seconds of CPU). It
computes three tiny maps in this process (a planar arm, a spatial arm with the default
criterion and ``pcs2``, a redundant arm with the rank test), queries a shipped map and
certifies a clearance and a path on a square and a redundant arm: the same kernels, with
the same argument types, as any robot or map. Where the cache lives, and the compiled
kernels the package ships (which make this step fast on a fresh install of x86-64-v3
hosts): ``smap_core._kernel_cache``; ``scripts/build_kernel_cache.py`` runs this
command to make them.
"""

from __future__ import annotations

import argparse
import time


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("warm", help="load or compile every kernel into the cache at once (needed only where the shipped compiled kernels do not fit: another CPU family, Python or numba)")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing")
    p.set_defaults(func=run)


_STEPS = (
    ("planar3", "planar3", None),
    ("spatial6-small", "spatial6-small", None),
    ("spatial6-small, pcs2", "spatial6-small", "pcs2"),
    ("spatial7-small", "spatial7-small", None),
)


def run(args: argparse.Namespace) -> int:
    import warnings

    import numpy as np

    from smap_core.engine.compute import compute_map
    from smap_core.engine.request import MapRequest
    from smap_core.maps.smap import load_map
    from smap_core.resources import shipped

    say = (lambda text: None) if args.quiet else print
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for label, scenario, criterion in _STEPS:
            t = time.perf_counter()
            compute_map(MapRequest.from_scenario(scenario, initial_splits=1, epsilon=0.5, criterion=criterion), backend="process")
            say(f"warm: {label} kernels ready in {time.perf_counter() - t:.1f} s")
        t = time.perf_counter()
        smap = load_map(shipped("data") / "planar3.h5")
        q = 0.5 * (smap.search_lower + smap.search_upper)
        smap.distance(q)
        smap.certified_clearance(q)
        smap.segment_check(q, np.where(smap.searched, smap.search_upper, q))
        say(f"warm: map queries ready in {time.perf_counter() - t:.1f} s")
        t = time.perf_counter()
        from smap_core.certify import certify_clearance, certify_path, warm
        from smap_core.robot.robot import load_robot

        for name in ("spatial6", "spatial7"):
            robot = load_robot(name)
            warm(robot)
            q = 0.5 * (robot.lower + robot.upper)
            certify_clearance(robot, q, budget=8)
            certify_path(robot, np.stack([q, q + 0.05]), margin=0.01)
        say(f"warm: on-demand certificates ready in {time.perf_counter() - t:.1f} s")
    say(f"warm: done in {time.perf_counter() - start:.1f} s")
    return 0
