"""Does the criterion's reach on one box around q depend on the box's orientation?

For configurations drawn uniformly over spatial6's joint limits, the largest half-width r
(of 24 between 0.03 and 0.8 rad, all in one batched call) for which ``pj2``'s pivots
exclude 0 on (a) the cube ``[q - r, q + r]`` and (b) the same cube in coordinates rotated
so that its first axis is the float gradient of det J* (``q = q0 + r R x``, x in [-1, 1]^5,
R orthonormal: it holds the ball of radius r as the cube does), beside d, the first float
sign change of det J* along 64 random directions. If the reach were set by the distance
to the singular sheet, (b) would reach much further (a cube's corner lies sqrt(5) r away,
(b)'s faces across the sheet's normal only r).

    python benchmarks/probe_rotated_box.py [N]      # N configurations (30)

A measurement for the on-demand certificates (benchmarks/RESULTS.md); the rotated box is
not used by the library (the input models of (b) are built here, in numpy).
"""
import sys
import time
import warnings

import numpy as np
import smap_core  # noqa: E402
from smap_core.arith.taylor import TMSpace, TaylorModel
from smap_core.arith import taylor_ops, tm_kernels
from smap_core.robot import tm_tape
from smap_core.robot.det_gradient import det_and_gradient
from smap_core.engine import certificates as cert
from smap_core.certify import common

def rotated_models(space, q0, C, searched):
    """Input models (coef (B,2n,P), lo, hi) of q = q0 + C x (C: (B, n, m)); held coords constant."""
    B, n, m = C.shape
    P = space.size
    coeffs = np.zeros((P, B, n))
    coeffs[0] = q0
    coeffs[1:m+1] = np.moveaxis(C, 2, 0)  # (m, B, n)
    Q = TaylorModel._make(space, coeffs, np.zeros((B, n)), np.zeros((B, n)))
    S, Cs = taylor_ops.sincos(Q)
    coef = np.concatenate([np.moveaxis(Cs.coeffs, 0, -1), np.moveaxis(S.coeffs, 0, -1)], axis=1)
    rlo = np.concatenate([Cs.rem.lo, S.rem.lo], axis=-1)
    rhi = np.concatenate([Cs.rem.hi, S.rem.hi], axis=-1)
    return np.ascontiguousarray(coef), np.ascontiguousarray(rlo), np.ascontiguousarray(rhi)

def pivots(model, space, models):
    coef, rlo, rhi = tm_tape.generalized_jacobian_program(model).evaluate(space, models)["J"]
    B, d, e = coef.shape[:3]
    P, Q, good = cert._svd_factors(coef[..., 0])
    plo, phi = np.empty((B, d)), np.empty((B, d))
    order = space.order
    tm_kernels.precondition_eliminate(coef, rlo, rhi, P, Q, space.nvars, order, *tm_kernels.tables(space),
                                      np.ascontiguousarray(space.power_index[:, min(order, 2)]),
                                      tm_tape.kernel_constants(space, max(d, e)), plo, phi, cert._NO_BALL)
    return good & np.all((plo > 0) | (phi < 0), axis=1)

def frame(model, q, searched):
    det, g = det_and_gradient(model, q[None])
    g = g[0][searched]
    m = int(searched.sum())
    M = np.eye(m)
    M[:, 0] = g / np.linalg.norm(g)
    R, _ = np.linalg.qr(M)
    return R

robot = smap_core.load_robot("spatial6")
st = common.setting(robot, None, None)
model = robot.model
searched = st.searched
idx = np.flatnonzero(searched)
m = len(idx)
space = TMSpace(m, 2)
radii = np.geomspace(0.03, 0.8, 24)
rng = np.random.default_rng(0)
N = int(sys.argv[1]) if len(sys.argv) > 1 else 30
qs = st.lo + (st.hi - st.lo) * rng.random((N, robot.n))
# float distance: first det sign change along 64 directions
from smap_core.robot import float_kernels
def dist(q, rays=64):
    dirs = rng.normal(size=(rays, m)); dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    ts = np.linspace(0, 2.0, 401)[1:]
    pts = np.repeat(q[None], rays * len(ts), 0)
    pts[:, idx] += (dirs[:, None, :] * ts[None, :, None]).reshape(-1, m)
    det0 = float_kernels.det_generalized_jacobian(model, q[None])[0]
    d = float_kernels.det_generalized_jacobian(model, pts).reshape(rays, len(ts))
    inside = np.all((pts >= st.lo) & (pts <= st.hi), axis=1).reshape(rays, len(ts))
    ch = (np.sign(d) != np.sign(det0)) & inside
    best = np.inf
    for r in range(rays):
        k = np.flatnonzero(ch[r])
        if len(k): best = min(best, ts[k[0]])
    return best
res = []
with warnings.catch_warnings(), np.errstate(all="ignore"):
    warnings.simplefilter("ignore")
    for q in qs:
        R = frame(model, q, searched)
        best_rot = best_ax = 0.0
        t0 = time.perf_counter()
        C = np.zeros((len(radii), robot.n, m))
        C[:, idx, :] = radii[:, None, None] * R[None]
        ok = pivots(model, space, rotated_models(space, np.repeat(q[None], len(radii), 0), C, searched))
        t_rot = time.perf_counter() - t0
        if ok.any(): best_rot = radii[np.flatnonzero(ok).max()]
        # axis-aligned cube of the same half-width
        lo = np.repeat(q[None], len(radii), 0); hi = lo.copy()
        lo[:, idx] -= radii[:, None]; hi[:, idx] += radii[:, None]
        oka = cert.CRITERIA["pj2"](model, lo, hi)
        if oka.any(): best_ax = radii[np.flatnonzero(oka).max()]
        d = dist(q)
        res.append((d, best_rot, best_ax, t_rot))
        print(f"d {d:.3f}  rotated {best_rot:.3f} ({best_rot/d:.2f})  cube {best_ax:.3f} ({best_ax/d:.2f})  {t_rot*1e3:.1f} ms", flush=True)
r = np.array(res)
print("median ratio rotated", np.median(r[:,1]/r[:,0]), "cube", np.median(r[:,2]/r[:,0]), ">=d/2 rotated", np.mean(r[:,1]>=r[:,0]/2), "cube", np.mean(r[:,2] >= r[:,0]/2))
