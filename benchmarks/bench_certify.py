"""On-demand certificates (``smap_core.certify``): clearance at configurations, paths, the redundant arm.

Usage: ``python benchmarks/bench_certify.py [--count 1000] [--budget N] [--full] [--paths 5] [--count7 200]``

1. spatial6, ``--count`` configurations drawn uniformly over the full limits of
   panda_joint1, 2, 4, 5, 6 (panda_joint7 too; the singularities do not depend on it):
   ``certify_clearance`` time (the proof's own ``seconds``; median, p95), ``r_lo`` against
   a float estimate of the distance to the nearest singular configuration (the first sign
   change of the float det J* along ``--rays`` random directions, refined by bisection,
   inside the limits; reported beside, never used by the certificate), the same against a
   closer estimate ``d'`` (``nearest_on_sheet``: from those sign changes, the nearest point
   of the sheet det J* = 0 by a closest-point iteration, each point checked to be a sign
   change; 64 rays in five dimensions overestimate the distance), by bands of ``d'``,
   ``r_hi``, and the certified clearance that ``data/spatial6-full.h5`` gives at the same
   configurations.
2. ``--paths`` paths of 100 waypoints at margin 0.02 rad across the whole joint space: the
   certified planner's output (no map, towards the middle of the limits, resampled to 100
   waypoints at equal arc length) and straight lines between two uniform configurations
   (most cross a singular sheet): verdict and time.
3. spatial7 (6x7 J*), ``--count7`` configurations over its limits: ``r_lo`` time, p95.

Runs on one core (``sched_setaffinity`` where available, one thread for BLAS/numba).
Targets: spatial6 median <= 5 ms, p95 <= 20 ms, r_lo >= half the estimate for >= 90 %;
a 100-waypoint path in <= 0.5 s; spatial7 p95 <= 50 ms.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def float_distance(robot, q: np.ndarray, rays: int, rng: np.random.Generator, reach: float = 2.0,
                   samples: int = 200) -> float:
    """Float estimate of the distance from ``q`` to the nearest singular configuration inside
    the limits: the first det J* sign change along ``rays`` random directions (searched
    joints), refined by 30 bisections. inf if none is seen within ``reach``."""
    n = robot.n
    searched = np.ones(n, dtype=bool)
    searched[-1] = False
    u = rng.normal(size=(rays, n))
    u[:, ~searched] = 0.0
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    t = np.linspace(0.0, reach, samples + 1)[1:]
    pts = q + t[None, :, None] * u[:, None, :]
    inside = np.all((pts >= robot.lower) & (pts <= robot.upper), axis=2)
    d0 = np.sign(robot.det_generalized_jacobian(q))
    det = robot.det_generalized_jacobian(np.clip(pts, robot.lower, robot.upper).reshape(-1, n)).reshape(rays, samples)
    change = (np.sign(det) != d0) & inside
    rows = np.flatnonzero(change.any(axis=1))
    if rows.size == 0:
        return np.inf
    k = np.argmax(change[rows], axis=1)
    lo = np.where(k > 0, t[np.maximum(k - 1, 0)], 0.0)
    hi = t[k]
    uu = u[rows]
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        same = np.sign(robot.det_generalized_jacobian(q + mid[:, None] * uu)) == d0
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
    return float(np.min(hi))


def nearest_on_sheet(robot, q: np.ndarray, d_ray: float, rays: int, rng: np.random.Generator,
                     starts: int = 8, steps: int = 25) -> float:
    """A closer float estimate of the distance to the nearest singular configuration: from
    the nearest sign changes along ``rays`` random directions (``float_distance``'s), the
    closest-point iteration on the sheet det J* = 0 (``q`` projected on the tangent plane at
    the current point, then Newton steps back onto the sheet along the gradient). A point
    counts only where det J* changes sign within 1e-7 rad across it, inside the limits;
    each is a singular configuration, so the result (the smallest such distance, at most
    ``d_ray``) is still an upper bound of the true distance."""
    if not np.isfinite(d_ray):
        return d_ray
    n = robot.n
    S = np.ones(n, dtype=bool)
    S[-1] = False
    det = robot.det_generalized_jacobian
    u = rng.normal(size=(rays, n))
    u[:, ~S] = 0.0
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    t = np.linspace(0.0, 2.0, 201)[1:]
    pts = q + t[None, :, None] * u[:, None, :]
    inside = np.all((pts >= robot.lower) & (pts <= robot.upper), axis=2)
    change = (np.sign(det(np.clip(pts, robot.lower, robot.upper).reshape(-1, n)).reshape(rays, -1)) != np.sign(det(q))) & inside
    rows = np.flatnonzero(change.any(axis=1))
    if rows.size == 0:
        return d_ray
    k = np.argmax(change[rows], axis=1)
    p = pts[rows, k]
    p = p[np.argsort(np.linalg.norm(p - q, axis=1))[:starts]]
    h = 1e-6
    eye = h * np.eye(n)[S]

    def grad(x):  # (K, n): central differences over the searched joints
        g = np.zeros_like(x)
        fp = det((x[:, None, :] + eye[None]).reshape(-1, n)).reshape(len(x), -1)
        fm = det((x[:, None, :] - eye[None]).reshape(-1, n)).reshape(len(x), -1)
        g[:, S] = (fp - fm) / (2 * h)
        return g

    for _ in range(steps):
        g = grad(p)
        nh = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
        p = q + np.sum((p - q) * nh, axis=1, keepdims=True) * nh  # q's foot on the tangent plane
        for _ in range(3):  # back onto the sheet along the gradient
            g = grad(p)
            p = p - (det(p) / np.maximum(np.sum(g * g, axis=1), 1e-300))[:, None] * g
    g = grad(p)
    nh = 1e-7 * g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
    ok = (np.sign(det(p - nh)) * np.sign(det(p + nh)) < 0) & np.all((p >= robot.lower) & (p <= robot.upper), axis=1)
    dist = np.linalg.norm(np.where(S, p - q, 0.0), axis=1)[ok]
    return float(min(d_ray, dist.min() + 1e-7)) if dist.size else d_ray


def _pct(values, p) -> float:
    return float(np.percentile(np.asarray(values), p))


def bench_clearance(count: int, budget: int | None, rays: int, seed: int, use_map: bool, enough: dict) -> None:
    import smap_core
    from smap_core.certify.common import warm
    from smap_core.resources import shipped

    robot = smap_core.load_robot("spatial6")
    smap = smap_core.load_map(shipped("data") / "spatial6-full.h5") if use_map else None
    warm(robot, smap)
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.lower, robot.upper, (count, robot.n))
    secs, cpu, r_lo, r_hi, est, boxes, near = [], [], [], [], [], [], []
    m_secs, m_cpu, m_r_lo, m_boxes = [], [], [], []  # the same with the map as the proofs' cache
    for q in qs:
        if smap is not None:
            t = time.process_time()
            c = smap_core.certify_clearance(robot, q, smap=smap, budget=budget, **enough)
            m_cpu.append(time.process_time() - t)
            m_secs.append(c.seconds)
            m_r_lo.append(c.r_lo)
            m_boxes.append(c.boxes)
        t = time.process_time()
        c = smap_core.certify_clearance(robot, q, budget=budget, **enough)
        cpu.append(time.process_time() - t)
        secs.append(c.seconds)
        r_lo.append(c.r_lo)
        r_hi.append(np.nan if c.r_hi is None else c.r_hi)
        boxes.append(c.boxes)
        est.append(float_distance(robot, q, rays, rng))
        near.append(nearest_on_sheet(robot, q, est[-1], rays, rng))
    secs, r_lo, r_hi, est, near = map(np.array, (secs, r_lo, r_hi, est, near))
    ratio = r_lo / est
    print(f"spatial6, {count} uniform configurations, budget {budget if budget is not None else 'default'}, "
          f"enough {enough['enough'] if enough else 'default'}")
    print(f"  certify_clearance    median {1e3 * np.median(secs):.2f} ms, p95 {1e3 * _pct(secs, 95):.2f} ms, "
          f"max {1e3 * secs.max():.1f} ms; boxes median {np.median(boxes):.0f}")
    print(f"  its CPU time         median {1e3 * np.median(cpu):.2f} ms, p95 {1e3 * _pct(cpu, 95):.2f} ms "
          "(the process's own: less sensitive to other jobs on the machine)")
    print(f"  float estimate d     median {np.median(est):.3f} rad (p5 {_pct(est, 5):.3f}, p95 {_pct(est, 95):.3f}); "
          f"no sign change seen: {np.mean(~np.isfinite(est)):.1%}")
    print(f"  r_lo                 median {np.median(r_lo):.3f} rad; r_lo > 0: {np.mean(r_lo > 0):.1%}")
    print(f"  r_lo / d             median {np.median(ratio):.2f}; >= 1/2: {np.mean(ratio >= 0.5):.1%}; "
          f">= 1/4: {np.mean(ratio >= 0.25):.1%}; above 1 (unsound if the estimate were exact): {np.mean(ratio > 1):.1%}")
    rn = r_lo / near
    print(f"  d' (the nearest point on the sheet from those sign changes: closest-point iteration, each point a sign change) "
          f"median {np.median(near):.3f} rad, d'/d median {np.median(near[np.isfinite(est)] / est[np.isfinite(est)]):.2f}")
    print(f"  r_lo / d'            median {np.median(rn):.2f}; >= 1/2: {np.mean(rn >= 0.5):.1%}; >= 1/4: {np.mean(rn >= 0.25):.1%}; "
          f"above 1: {np.mean(rn > 1):.1%}")
    _print_bands(near, r_lo, share=True)
    have = np.isfinite(r_hi)
    print(f"  r_hi                 proven for {np.mean(have):.1%}; r_hi / d median {np.median(r_hi[have] / est[have]):.2f}")
    if smap is not None:
        cl = smap.certified_clearance(qs)
        m = np.where(cl.outside, 0.0, cl.value)
        mr = m / est
        print(f"  spatial6-full.h5     clearance median {np.median(m):.3f} rad; 0 for {np.mean(m == 0):.1%}; "
              f"/ d median {np.median(mr):.2f}; >= 1/2: {np.mean(mr >= 0.5):.1%}; r_lo >= map's: {np.mean(r_lo >= m):.1%}")
        both = np.maximum(r_lo, m) / est  # what certify_clearance(..., smap=map) gives, at least
        print(f"  max(r_lo, map's) / d median {np.median(both):.2f}; >= 1/2: {np.mean(both >= 0.5):.1%}")
        both = np.maximum(r_lo, m) / near
        far = near >= 0.4
        print(f"  max(r_lo, map's) / d' >= 1/2: {np.mean(both >= 0.5):.1%} (where d' >= 0.4: {np.mean(both[far] >= 0.5):.1%}; "
              f"the map's alone there {np.mean(m[far] / near[far] >= 0.5):.1%})")
        m_secs, m_r_lo = np.array(m_secs), np.array(m_r_lo)
        print(f"  certify_clearance(..., smap=spatial6-full.h5), the map as the proofs' cache (far from the sheets its boxes refined):")
        print(f"    time               median {1e3 * np.median(m_secs):.2f} ms, p95 {1e3 * _pct(m_secs, 95):.2f} ms; "
              f"CPU median {1e3 * np.median(m_cpu):.2f} ms, p95 {1e3 * _pct(m_cpu, 95):.2f} ms; boxes median {np.median(m_boxes):.0f}")
        print(f"    r_lo               median {np.median(m_r_lo):.3f} rad; r_lo > 0: {np.mean(m_r_lo > 0):.1%}; "
              f"/ d >= 1/2: {np.mean(m_r_lo / est >= 0.5):.1%}; / d' >= 1/2: {np.mean(m_r_lo / near >= 0.5):.1%}; "
              f"above 1: {np.mean(m_r_lo / near > 1):.1%}")
        _print_bands(near, m_r_lo, m_secs)


def _print_bands(near: np.ndarray, r_lo: np.ndarray, secs: np.ndarray | None = None, *, share: bool = False) -> None:
    """``r_lo / d' >= 1/2`` and the median ``r_lo`` by band of ``d'`` (with ``share``, the
    configurations' share in each; with ``secs``, the median proof time)."""
    for lo_, hi_ in ((0, 0.1), (0.1, 0.2), (0.2, 0.4), (0.4, np.inf)):
        sel = (near >= lo_) & (near < hi_)
        if sel.any():
            head = f"{np.mean(sel):.1%} of them, " if share else ""
            tail = f", median {1e3 * np.median(secs[sel]):.2f} ms" if secs is not None else ""
            print(f"    d' in [{lo_:.1f}, {hi_:.1f}): {head}r_lo / d' >= 1/2 for {np.mean(r_lo[sel] / near[sel] >= 0.5):.1%}, "
                  f"median r_lo {np.median(r_lo[sel]):.3f} rad{tail}")


def _resample(path: np.ndarray, m: int) -> np.ndarray:
    """``m`` waypoints at equal arc length along the polyline ``path`` (its corners may be cut)."""
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
    s = np.linspace(0.0, arc[-1], m)
    return np.stack([np.interp(s, arc, path[:, j]) for j in range(path.shape[1])], axis=1)


def _report(robot, name: str, path: np.ndarray, budget: int | None) -> None:
    import smap_core

    t = time.perf_counter()
    c = smap_core.certify_path(robot, path, margin=0.02, budget=budget)
    wall = time.perf_counter() - t
    where = "" if c.segment is None else f" at segment {c.segment}, t = {c.t:.3f}"
    length = float(np.sum(np.linalg.norm(np.diff(path[:, :5], axis=0), axis=1)))
    print(f"  {name}, {len(path)} waypoints, length {length:.2f} rad: {c.verdict}{where}; {c.boxes} boxes, "
          f"{1e3 * c.seconds:.0f} ms ({1e3 * wall:.0f} ms wall)")


def bench_paths(count: int, seed: int, budget: int | None) -> None:
    import smap_core
    from smap_core.certify.common import warm

    robot = smap_core.load_robot("spatial6")
    warm(robot)
    rng = np.random.default_rng(seed)
    print("spatial6, paths at margin 0.02 rad")
    starts = [np.array([0.3, -0.5, -1.5, 0.4, 1.2, 0.0])]
    starts += list(rng.uniform(robot.lower, robot.upper, (4 * count, robot.n)))
    made = 0
    for q0 in starts:
        if made == count:
            break
        try:  # the certified planner's output, resampled to 100 waypoints
            res = smap_core.plan(None, robot, q0, cost="goal:" + ",".join(map(str, robot.neutral)), delta=0.02,
                                 max_iter=60)
        except smap_core.SmapError:
            continue  # a start within 0.02 of the singular set
        if res.nit < 5:
            continue
        made += 1
        _report(robot, f"planner ({res.nit} steps) resampled", _resample(res.iterates, 100), budget)
    for _ in range(count):
        a, b = rng.uniform(robot.lower, robot.upper, (2, robot.n))
        _report(robot, "straight line", a + np.linspace(0.0, 1.0, 100)[:, None] * (b - a), budget)


def bench_seven(count: int, seed: int, budget: int | None) -> None:
    import smap_core
    from smap_core.certify.common import warm

    robot = smap_core.load_robot("spatial7")
    warm(robot)
    rng = np.random.default_rng(seed)
    secs, cpu, r_lo = [], [], []
    for q in rng.uniform(robot.lower, robot.upper, (count, robot.n)):
        t = time.process_time()
        c = smap_core.certify_clearance(robot, q, budget=budget)
        cpu.append(time.process_time() - t)
        secs.append(c.seconds)
        r_lo.append(c.r_lo)
    secs, cpu, r_lo = np.array(secs), np.array(cpu), np.array(r_lo)
    print(f"spatial7 (6x7 J*), {count} uniform configurations: median {1e3 * np.median(secs):.2f} ms, "
          f"p95 {1e3 * _pct(secs, 95):.2f} ms (CPU median {1e3 * np.median(cpu):.2f} ms, p95 {1e3 * _pct(cpu, 95):.2f} ms); "
          f"r_lo median {np.median(r_lo):.3f} rad, > 0 for {np.mean(r_lo > 0):.1%}")


def bench_weyl(count: int, seed: int) -> None:
    """The Weyl-type lever, measured: ``sigma_min(J*(q)) > ||J*(p) - J*(q)||_F`` for all ``p``
    of the cube ``[q - r, q + r]`` (the bound from the order-2 Taylor model of J* on the cube:
    the sum of its non-constant coefficients' magnitudes, the remainder and the constant's
    offset from J*(q), per entry), largest such r on a grid. ``sigma_min`` in floats: an
    optimistic stand-in for a verified lower bound, so a verified bound is smaller still."""
    import smap_core
    from smap_core.arith.taylor import TMSpace
    from smap_core.robot import tm_tape

    robot = smap_core.load_robot("spatial6")
    rng = np.random.default_rng(seed)
    S = np.array([True] * 5 + [False])
    space = TMSpace(5, 2)
    rs = np.geomspace(1e-4, 1.0, 60)
    out, cover, est = [], [], []
    for q in rng.uniform(robot.lower, robot.upper, (count, robot.n)):
        J = robot.generalized_jacobian(q)
        smin = np.linalg.svd(J, compute_uv=False)[-1]
        lo, hi = np.where(S, q - rs[:, None], q), np.where(S, q + rs[:, None], q)
        coef, rlo, rhi = tm_tape.generalized_jacobian(robot.model, space, lo, hi, list(range(5)))
        E = np.abs(coef[..., 1:]).sum(-1) + np.maximum(np.abs(rlo), np.abs(rhi)) + np.abs(coef[..., 0] - J)
        ok = np.sqrt((E ** 2).sum((1, 2))) < smin
        out.append(rs[ok].max() if ok.any() else 0.0)
        cover.append(smap_core.certify_clearance(robot, q).r_lo)
        est.append(float_distance(robot, q, 64, rng))
    out, cover, est = map(np.array, (out, cover, est))
    print(f"Weyl-type bound, {count} spatial6 configurations: radius median {np.median(out):.4f} rad "
          f"(/ d median {np.median(out / est):.3f}); the cover's r_lo median {np.median(cover):.3f} rad "
          f"(/ d {np.median(cover / est):.2f}); Weyl larger for {np.mean(out > cover):.0%}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=1000, help="spatial6 configurations (1000)")
    ap.add_argument("--budget", type=int, help="boxes per certificate (default: the library's)")
    ap.add_argument("--rays", type=int, default=64, help="directions of the float distance estimate (64)")
    ap.add_argument("--paths", type=int, default=5, help="100-waypoint paths (5)")
    ap.add_argument("--count7", type=int, default=200, help="spatial7 configurations (200)")
    ap.add_argument("--weyl", type=int, default=0, help="configurations for the Weyl-type lever's measurement (0: skip)")
    ap.add_argument("--no-map", action="store_true", help="skip the spatial6-full.h5 comparison")
    ap.add_argument("--full", action="store_true",
                    help="certify_clearance(enough=None): spend the whole budget (default: stop at the library's ENOUGH)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    if args.count:
        bench_clearance(args.count, args.budget, args.rays, args.seed, not args.no_map, {"enough": None} if args.full else {})
    if args.paths:
        bench_paths(args.paths, args.seed + 1, None)
    if args.count7:
        bench_seven(args.count7, args.seed + 2, args.budget)
    if args.weyl:
        bench_weyl(args.weyl, args.seed + 3)


if __name__ == "__main__":
    main()
