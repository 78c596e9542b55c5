"""Compiled (numba) float kernel for ``J*`` and ``det J*`` of a batch of configurations.

The float path of ``Robot.generalized_jacobian`` / ``det_generalized_jacobian``: the
explorer, the planner, the CLI and the engine's float pre-pass (sign changes of
``det J*`` between sample points) call it millions of times. It computes, ``LANES``
configurations at a time (every step a loop over them, which the compiler vectorizes),
exactly the closed form of ``dynamics.generalized_jacobian`` (eq. 8 with ``M_b^-1`` by
its block structure):

* forward kinematics ``R_k = R_{k-1} (A0 + cos q A1 + sin q A2)`` (``ChainModel.rot_terms``),
  joint origins, axes, body CoMs and inertias in ``S``;
* tip-to-root sums of mass, first moment and inertia about the origin of ``S``, and the
  sub-chain momenta ``P_j = z_j x (h_j - m_j p_j)``, ``L_j = I_O^(j) z_j - h_j x (z_j x p_j)``
  (the columns of ``M_bm``);
* spatial: ``w_b = -I_c^-1 (L - c x P)``, ``v_b = c x w_b - P / m`` and
  ``J*[:, j] = [v_b + w_b x p_e + z_j x (p_e - p_j); w_b + z_j]``;
  planar (x-z): ``X = M_b^-1 [P_x, P_z, L_y]`` with the planar ``M_b`` and
  ``J*[:, j] = [v_x - X_0 - p_z X_2, v_z - X_1 + p_x X_2, z_y - X_2]``;
* ``det J*`` by LU with partial pivoting, in the same lanes.

A configuration's result does not depend on its lane or its batch (per lane the same
operations in the same order; ``tests/robot/test_float_kernels.py``). The cosine and sine
of a coordinate equal to the one before it in the batch, bit for bit, are reused: the
sample points of a box share most of their coordinates.

It is float arithmetic only (no rounding control): nothing certified rests on it. The
engine uses it to *find* candidate sign changes, which ``engine.probes.proven_singular`` then
proves with interval arithmetic. ``tests/robot/test_float_kernels.py`` checks it against the
generic numpy/interval code of ``smap_core.robot.dynamics`` and against pinocchio.
"""

from __future__ import annotations

import numba
from smap_core import _kernel_cache  # noqa: F401  (before any kernel: the kernel cache's place, the CPU)
import numpy as np

from smap_core.errors import SmapError
from smap_core.robot.model import ChainModel

_jit = numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")


LANES = 64
"""Configurations per pass of :func:`_jstar_lanes`: each of its steps is one loop over
them, the lane axis last in every work array (independent chains the compiler can
interleave and vectorize)."""


@_jit
def _jstar_lanes(Q, start, A0, A1, A2, t_prev, axes, masses, coms, inertias, t_ee, planar, out, R, p, z, rc, Ic, Pm, Lm, cs, Mk, v3, IO, s1, last, last_cs):
    """J* of configurations ``Q[start : start + LANES]`` into ``out (m, n, LANES)`` (lanes
    past the end of ``Q`` repeat its last row). Work arrays, lane axis last: R, Ic
    (n+1, 3, 3, L), p, z, rc (n+1, 3, L) with rows 0 of R, p, rc, Ic set by the caller
    (identity, zero, the base's CoM and inertia), Pm, Lm (n, 3, L), cs (2, n, L), Mk
    (2, 3, 3, L), v3 (3, 3, L), IO (3, 3, L), s1 (11, L); ``last (n,)``, ``last_cs (2, n)``:
    the latest coordinate of each joint whose cosine and sine were computed, and those (NaN
    before the first).

    Per lane these are the operations of one configuration in one fixed order (every sum
    as written, left to right), so a configuration's J* does not depend on its lane or its
    batch."""
    B, n = Q.shape
    L = out.shape[2]  # a run-time trip count: the compiler vectorizes the loops instead of unrolling them
    for l in range(L):
        b = min(start + l, B - 1)
        for k in range(n):
            x = Q[b, k]
            # Sample points of one box share most coordinates with the point before them:
            # the same x (bit for bit: signs of zero compared too) has the same cosine and sine.
            if x == last[k] and (x != 0.0 or np.copysign(1.0, x) == np.copysign(1.0, last[k])):
                cs[0, k, l] = last_cs[0, k]
                cs[1, k, l] = last_cs[1, k]
            else:
                c, s_ = np.cos(x), np.sin(x)
                cs[0, k, l] = c
                cs[1, k, l] = s_
                last[k] = x
                last_cs[0, k] = c
                last_cs[1, k] = s_
    F, T = Mk[0], Mk[1]  # the joint's rotation factor; I R^T
    for k in range(n):
        # R_{k+1} = R_k (A0 + cos q A1 + sin q A2), p_{k+1} = p_k + R_k t_k.
        for a in range(3):
            for j in range(3):
                a0, a1, a2 = A0[k, a, j], A1[k, a, j], A2[k, a, j]
                for l in range(L):
                    F[a, j, l] = a0 + cs[0, k, l] * a1 + cs[1, k, l] * a2
        for i in range(3):
            t0, t1, t2 = t_prev[k, 0], t_prev[k, 1], t_prev[k, 2]
            for l in range(L):
                p[k + 1, i, l] = p[k, i, l] + R[k, i, 0, l] * t0 + R[k, i, 1, l] * t1 + R[k, i, 2, l] * t2
            for j in range(3):
                for l in range(L):
                    R[k + 1, i, j, l] = 0.0 + R[k, i, 0, l] * F[0, j, l] + R[k, i, 1, l] * F[1, j, l] + R[k, i, 2, l] * F[2, j, l]
        for i in range(3):
            x0, x1, x2 = axes[k, 0], axes[k, 1], axes[k, 2]
            m0, m1, m2 = coms[k + 1, 0], coms[k + 1, 1], coms[k + 1, 2]
            for l in range(L):
                r0, r1, r2 = R[k + 1, i, 0, l], R[k + 1, i, 1, l], R[k + 1, i, 2, l]
                z[k + 1, i, l] = 0.0 + r0 * x0 + r1 * x1 + r2 * x2
                rc[k + 1, i, l] = p[k + 1, i, l] + r0 * m0 + r1 * m1 + r2 * m2
        # Ic = R (I R^T), the factor I R^T made once
        for a in range(3):
            g0, g1, g2 = inertias[k + 1, a, 0], inertias[k + 1, a, 1], inertias[k + 1, a, 2]
            for j in range(3):
                for l in range(L):
                    T[a, j, l] = 0.0 + g0 * R[k + 1, j, 0, l] + g1 * R[k + 1, j, 1, l] + g2 * R[k + 1, j, 2, l]
        for i in range(3):
            for j in range(3):
                for l in range(L):
                    Ic[k + 1, i, j, l] = 0.0 + R[k + 1, i, 0, l] * T[0, j, l] + R[k + 1, i, 1, l] * T[1, j, l] + R[k + 1, i, 2, l] * T[2, j, l]
    pe, H = v3[0], v3[1]
    M = s1[0]
    e0, e1, e2 = t_ee[0], t_ee[1], t_ee[2]
    for i in range(3):
        for l in range(L):
            pe[i, l] = p[n, i, l] + R[n, i, 0, l] * e0 + R[n, i, 1, l] * e1 + R[n, i, 2, l] * e2
            H[i, l] = 0.0
        for j in range(3):
            for l in range(L):
                IO[i, j, l] = 0.0
    for l in range(L):
        M[l] = 0.0
    # Tip-to-root sums: mass M, first moment H, inertia about the origin of S (I_O).
    for k in range(n, -1, -1):
        mk = masses[k]
        for l in range(L):
            M[l] += mk
            q0, q1, q2 = rc[k, 0, l], rc[k, 1, l], rc[k, 2, l]
            rr = q0 * q0 + q1 * q1 + q2 * q2
            H[0, l] += mk * q0
            H[1, l] += mk * q1
            H[2, l] += mk * q2
            # Off the diagonal ``r_i r_j - 0.0`` is ``r_i r_j``, exactly.
            IO[0, 0, l] += Ic[k, 0, 0, l] - mk * (q0 * q0 - rr)
            IO[0, 1, l] += Ic[k, 0, 1, l] - mk * (q0 * q1)
            IO[0, 2, l] += Ic[k, 0, 2, l] - mk * (q0 * q2)
            IO[1, 0, l] += Ic[k, 1, 0, l] - mk * (q1 * q0)
            IO[1, 1, l] += Ic[k, 1, 1, l] - mk * (q1 * q1 - rr)
            IO[1, 2, l] += Ic[k, 1, 2, l] - mk * (q1 * q2)
            IO[2, 0, l] += Ic[k, 2, 0, l] - mk * (q2 * q0)
            IO[2, 1, l] += Ic[k, 2, 1, l] - mk * (q2 * q1)
            IO[2, 2, l] += Ic[k, 2, 2, l] - mk * (q2 * q2 - rr)
        if k >= 1:
            for l in range(L):
                z0, z1, z2 = z[k, 0, l], z[k, 1, l], z[k, 2, l]
                p0, p1, p2 = p[k, 0, l], p[k, 1, l], p[k, 2, l]
                h0, h1, h2 = H[0, l], H[1, l], H[2, l]
                d0, d1, d2 = h0 - M[l] * p0, h1 - M[l] * p1, h2 - M[l] * p2
                Pm[k - 1, 0, l] = z1 * d2 - z2 * d1
                Pm[k - 1, 1, l] = z2 * d0 - z0 * d2
                Pm[k - 1, 2, l] = z0 * d1 - z1 * d0
                f0 = z1 * p2 - z2 * p1
                f1 = z2 * p0 - z0 * p2
                f2 = z0 * p1 - z1 * p0
                Lm[k - 1, 0, l] = (IO[0, 0, l] * z0 + IO[0, 1, l] * z1 + IO[0, 2, l] * z2) - (h1 * f2 - h2 * f1)
                Lm[k - 1, 1, l] = (IO[1, 0, l] * z0 + IO[1, 1, l] * z1 + IO[1, 2, l] * z2) - (h2 * f0 - h0 * f2)
                Lm[k - 1, 2, l] = (IO[2, 0, l] * z0 + IO[2, 1, l] * z1 + IO[2, 2, l] * z2) - (h0 * f1 - h1 * f0)
    X = s1  # per lane: M_b^-1 by its adjugate (i00 i01 i02 i11 i12 i22), its determinant, the CoM
    if planar:
        # Planar M_b = [[m, 0, h_z], [0, m, -h_x], [h_z, -h_x, I_yy]], inverted by its adjugate.
        for l in range(L):
            a, b_, c_ = M[l], 0.0, H[2, l]
            d, e, f = M[l], -H[0, l], IO[1, 1, l]
            X[1, l], X[2, l], X[3, l] = d * f - e * e, c_ * e - b_ * f, b_ * e - c_ * d
            X[4, l], X[5, l], X[6, l] = a * f - c_ * c_, b_ * c_ - a * e, a * d - b_ * b_
            X[7, l] = a * X[1, l] + b_ * X[2, l] + c_ * X[3, l]
        for j in range(n):
            for l in range(L):
                i00, i01, i02, i11, i12, i22, det = X[1, l], X[2, l], X[3, l], X[4, l], X[5, l], X[6, l], X[7, l]
                r0, r1, r2 = Pm[j, 0, l], Pm[j, 2, l], Lm[j, 1, l]
                x0 = (i00 * r0 + i01 * r1 + i02 * r2) / det
                x1 = (i01 * r0 + i11 * r1 + i12 * r2) / det
                x2 = (i02 * r0 + i12 * r1 + i22 * r2) / det
                zj0, zj1, zj2 = z[j + 1, 0, l], z[j + 1, 1, l], z[j + 1, 2, l]
                dx, dy, dz = pe[0, l] - p[j + 1, 0, l], pe[1, l] - p[j + 1, 1, l], pe[2, l] - p[j + 1, 2, l]
                vx = zj1 * dz - zj2 * dy
                vz = zj0 * dy - zj1 * dx
                out[0, j, l] = vx - (x0 + pe[2, l] * x2)
                out[1, j, l] = vz - (x1 - pe[0, l] * x2)
                out[2, j, l] = zj1 - x2
        return
    # Spatial: system CoM c, inertia about it I_c = I_O + m skew(c)^2.
    for l in range(L):
        Ml = M[l]
        c0, c1, c2 = H[0, l] / Ml, H[1, l] / Ml, H[2, l] / Ml
        cc = c0 * c0 + c1 * c1 + c2 * c2
        a = IO[0, 0, l] + Ml * (c0 * c0 - cc)
        b_ = IO[0, 1, l] + Ml * (c0 * c1)
        c_ = IO[0, 2, l] + Ml * (c0 * c2)
        d = IO[1, 1, l] + Ml * (c1 * c1 - cc)
        e = IO[1, 2, l] + Ml * (c1 * c2)
        f = IO[2, 2, l] + Ml * (c2 * c2 - cc)
        X[1, l], X[2, l], X[3, l] = d * f - e * e, c_ * e - b_ * f, b_ * e - c_ * d
        X[4, l], X[5, l], X[6, l] = a * f - c_ * c_, b_ * c_ - a * e, a * d - b_ * b_
        X[7, l] = a * X[1, l] + b_ * X[2, l] + c_ * X[3, l]
        X[8, l], X[9, l], X[10, l] = c0, c1, c2
    for j in range(n):
        for l in range(L):
            i00, i01, i02, i11, i12, i22, det = X[1, l], X[2, l], X[3, l], X[4, l], X[5, l], X[6, l], X[7, l]
            c0, c1, c2 = X[8, l], X[9, l], X[10, l]
            Ml = M[l]
            pe0, pe1, pe2 = pe[0, l], pe[1, l], pe[2, l]
            P0, P1, P2 = Pm[j, 0, l], Pm[j, 1, l], Pm[j, 2, l]
            r0 = Lm[j, 0, l] - (c1 * P2 - c2 * P1)
            r1 = Lm[j, 1, l] - (c2 * P0 - c0 * P2)
            r2 = Lm[j, 2, l] - (c0 * P1 - c1 * P0)
            w0 = -(i00 * r0 + i01 * r1 + i02 * r2) / det
            w1 = -(i01 * r0 + i11 * r1 + i12 * r2) / det
            w2 = -(i02 * r0 + i12 * r1 + i22 * r2) / det
            vb0 = c1 * w2 - c2 * w1 - P0 / Ml
            vb1 = c2 * w0 - c0 * w2 - P1 / Ml
            vb2 = c0 * w1 - c1 * w0 - P2 / Ml
            zj0, zj1, zj2 = z[j + 1, 0, l], z[j + 1, 1, l], z[j + 1, 2, l]
            dx, dy, dz = pe0 - p[j + 1, 0, l], pe1 - p[j + 1, 1, l], pe2 - p[j + 1, 2, l]
            out[0, j, l] = vb0 + (w1 * pe2 - w2 * pe1) + (zj1 * dz - zj2 * dy)
            out[1, j, l] = vb1 + (w2 * pe0 - w0 * pe2) + (zj2 * dx - zj0 * dz)
            out[2, j, l] = vb2 + (w0 * pe1 - w1 * pe0) + (zj0 * dy - zj1 * dx)
            out[3, j, l] = w0 + zj0
            out[4, j, l] = w1 + zj1
            out[5, j, l] = w2 + zj2


@_jit
def _det_lu_lanes(A, det, piv, dead):
    """Determinant of each lane's square matrix ``A (m, m, L)`` by LU with partial pivoting
    (overwrites ``A``) into ``det (L,)``; ``piv (L,)`` int, ``dead (L,)`` bool: work arrays.

    Per lane the operations of the textbook loop, in its order: the first largest
    ``|A[i, k]|`` as the pivot, a row swap negating the determinant, and 0 as soon as a
    pivot is 0 (the other lanes go on; what that lane computes after it is not read)."""
    m = A.shape[0]
    L = A.shape[2]
    for l in range(L):
        det[l] = 1.0
        dead[l] = False
    for k in range(m):
        for l in range(L):
            piv[l] = k
        for i in range(k + 1, m):
            for l in range(L):
                if abs(A[i, k, l]) > abs(A[piv[l], k, l]):
                    piv[l] = i
        for l in range(L):
            r = piv[l]
            if r != k:
                for j in range(m):
                    x = A[k, j, l]
                    A[k, j, l] = A[r, j, l]
                    A[r, j, l] = x
                det[l] = -det[l]
            d = A[k, k, l]
            det[l] *= d
            if d == 0.0:
                dead[l] = True
        for i in range(k + 1, m):
            for l in range(L):
                f = A[i, k, l] / A[k, k, l]
                for j in range(k + 1, m):
                    A[i, j, l] -= f * A[k, j, l]
    for l in range(L):
        if dead[l]:
            det[l] = 0.0


@_jit
def _batch(Q, A0, A1, A2, t_prev, axes, masses, coms, inertias, t_ee, planar, J, dets, want_det):
    B, n = Q.shape
    L = max(1, min(LANES, B))  # a small batch in as few lanes
    R = np.empty((n + 1, 3, 3, L))
    p = np.empty((n + 1, 3, L))
    z = np.zeros((n + 1, 3, L))
    rc = np.empty((n + 1, 3, L))
    Ic = np.empty((n + 1, 3, 3, L))
    for i in range(3):
        for l in range(L):
            p[0, i, l] = 0.0
            rc[0, i, l] = coms[0, i]
        for j in range(3):
            for l in range(L):
                R[0, i, j, l] = 1.0 if i == j else 0.0
                Ic[0, i, j, l] = inertias[0, i, j]
    m = 3 if planar else 6
    out = np.empty((m, n, L))
    Pm = np.empty((n, 3, L))
    Lm = np.empty((n, 3, L))
    cs = np.empty((2, n, L))
    Mk = np.empty((2, 3, 3, L))
    v3 = np.empty((3, 3, L))
    IO = np.empty((3, 3, L))
    s1 = np.empty((11, L))
    last = np.full(n, np.nan)
    last_cs = np.empty((2, n))
    det = np.empty(L)
    piv = np.empty(L, dtype=np.int64)
    dead = np.empty(L, dtype=np.bool_)
    keep = J.shape[0] == B
    for start in range(0, B, L):
        _jstar_lanes(Q, start, A0, A1, A2, t_prev, axes, masses, coms, inertias, t_ee, planar, out, R, p, z, rc, Ic, Pm, Lm, cs, Mk, v3, IO, s1, last, last_cs)
        used = min(L, B - start)
        if keep:
            for l in range(used):
                for i in range(m):
                    for j in range(n):
                        J[start + l, i, j] = out[i, j, l]
        if want_det:
            _det_lu_lanes(out, det, piv, dead)
            for l in range(used):
                dets[start + l] = det[l]


def _constants(model: ChainModel) -> tuple:
    cached = getattr(model, "_float_kernel_constants", None)
    if cached is None:
        A0, A1, A2 = (np.ascontiguousarray(a) for a in model.rot_terms)
        cached = (
            A0,
            A1,
            A2,
            np.ascontiguousarray(model.Ts_prev_joint[:, :3, 3]),
            np.ascontiguousarray(model.axes, dtype=np.float64),
            np.ascontiguousarray(model.masses, dtype=np.float64),
            np.ascontiguousarray(model.coms, dtype=np.float64),
            np.ascontiguousarray(model.inertias, dtype=np.float64),
            np.ascontiguousarray(model.T_last_ee[:3, 3]),
            model.motion == "planar-xz",
        )
        object.__setattr__(model, "_float_kernel_constants", cached)  # frozen dataclass: a private cache
    return cached


def _flat(model: ChainModel, q: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(q, dtype=np.float64).reshape(-1, model.n))


def generalized_jacobian(model: ChainModel, q: np.ndarray) -> np.ndarray:
    """J* (eq. 8) for float ``q`` of shape (*batch, n). Shape: (*batch, m, n)."""
    Q = _flat(model, q)
    J = np.empty((len(Q), model.task_dim, model.n))
    _batch(Q, *_constants(model), J, np.empty(0), False)
    return J.reshape(np.shape(q)[:-1] + J.shape[1:])


def det_generalized_jacobian(model: ChainModel, q: np.ndarray) -> np.ndarray:
    """det J* for float ``q`` of shape (*batch, n), no J* kept. Shape: (*batch,)."""
    if model.task_dim != model.n:
        raise SmapError(f"det J* needs a square J*; robot {model.name!r} has {model.n} free joints for a {model.task_dim}-dimensional task")
    Q = _flat(model, q)
    dets = np.empty(len(Q))
    _batch(Q, *_constants(model), np.empty((0, 1, 1)), dets, True)
    return dets.reshape(np.shape(q)[:-1])
