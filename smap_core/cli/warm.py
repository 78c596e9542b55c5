"""``smap warm``: compile the engine's and the queries' kernels into numba's on-disk cache.

Run once after an install (``scripts/wheel_smoke.sh`` does): the first ``smap compute``
then loads the compiled kernels instead of compiling them (tens of seconds of CPU). It
computes three tiny maps in this process (a planar arm, a spatial arm with the default
criterion and ``pcs2``, a redundant arm with the rank test) and queries a shipped map:
the same kernels, with the same argument types, as any robot or map. The cache lives
beside the installed package where that folder is writable, else in the user's cache
folder (numba's own fallback; ``NUMBA_CACHE_DIR`` overrides both).
"""

from __future__ import annotations

import argparse
import time


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("warm", help="compile the kernels once into the cache (after an install)")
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
    say(f"warm: done in {time.perf_counter() - start:.1f} s")
    return 0
