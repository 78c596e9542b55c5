"""How large a cube around a configuration far from the singular sheets each Taylor-model
order proves: the reach behind the on-demand clearance (``smap_core.certify``).

Usage: ``python benchmarks/probe_order.py [COUNT] [ORDERS]`` (default ``20 3,4,5``).

spatial6 configurations drawn uniformly over the whole robot, kept where the nearest point
of the sheet (``bench_certify.nearest_on_sheet``, a float estimate) is 0.4 rad or more
away; for each, the largest half-width ``h`` such that ``certificates.pr(order=k, root=2)``
(the on-demand proofs' test on ``J*`` in the frame of body 2) proves the cube
``[q - h, q + h]`` over the searched joints, by 7 bisections of ``h`` in ``[0, 0.6]``.
Orders 1-3 run the compiled kernels, higher orders the numpy path.
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_certify import float_distance, nearest_on_sheet  # noqa: E402


def main() -> None:
    import smap_core
    from smap_core.engine import certificates as cert

    count = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    orders = [int(o) for o in (sys.argv[2] if len(sys.argv) > 2 else "3,4,5").split(",")]
    warnings.simplefilter("ignore")
    np.seterr(all="ignore")
    robot = smap_core.load_robot("spatial6")
    S = np.ones(robot.n, dtype=bool)
    S[-1] = False
    rng = np.random.default_rng(5)
    far = []
    while len(far) < count:
        q = rng.uniform(robot.lower, robot.upper)
        dn = nearest_on_sheet(robot, q, float_distance(robot, q, 64, rng), 64, rng)
        if dn >= 0.4:
            far.append((q, dn))
    dns = np.array([d for _, d in far])
    print(f"spatial6, {count} configurations 0.4 rad or more from the nearest point of the sheet (median {np.median(dns):.2f} rad)")
    for order in orders:
        hs, ts = [], []
        for q, _ in far:
            lo_h, hi_h = 0.0, 0.6
            t0 = time.process_time()
            for _ in range(7):
                h = 0.5 * (lo_h + hi_h)
                ok = cert.pr(robot.model, np.where(S, q - h, q)[None], np.where(S, q + h, q)[None], order=order, root=2)[0]
                lo_h, hi_h = (h, hi_h) if ok else (lo_h, h)
            ts.append((time.process_time() - t0) / 7)
            hs.append(lo_h)
        hs = np.array(hs)
        print(f"  order {order}: half-width proven median {np.median(hs):.3f} rad (p10 {np.percentile(hs, 10):.3f}, "
              f"p90 {np.percentile(hs, 90):.3f}); h / d' median {np.median(hs / dns):.2f}; "
              f"{1e3 * np.median(ts):.1f} ms per one-box call", flush=True)


if __name__ == "__main__":
    main()
