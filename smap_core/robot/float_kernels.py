"""Compiled (numba) float kernel for ``J*`` and ``det J*`` of a batch of configurations.

The float path of ``Robot.generalized_jacobian`` / ``det_generalized_jacobian``: the
explorer, the planner, the CLI and the engine's float pre-pass (sign changes of
``det J*`` between sample points) call it millions of times. It computes, per
configuration and without temporaries, exactly the closed form of
``dynamics.generalized_jacobian`` (eq. 8 with ``M_b^-1`` by its block structure):

* forward kinematics ``R_k = R_{k-1} (A0 + cos q A1 + sin q A2)`` (``ChainModel.rot_terms``),
  joint origins, axes, body CoMs and inertias in ``S``;
* tip-to-root sums of mass, first moment and inertia about the origin of ``S``, and the
  sub-chain momenta ``P_j = z_j x (h_j - m_j p_j)``, ``L_j = I_O^(j) z_j - h_j x (z_j x p_j)``
  (the columns of ``M_bm``);
* spatial: ``w_b = -I_c^-1 (L - c x P)``, ``v_b = c x w_b - P / m`` and
  ``J*[:, j] = [v_b + w_b x p_e + z_j x (p_e - p_j); w_b + z_j]``;
  planar (x-z): ``X = M_b^-1 [P_x, P_z, L_y]`` with the planar ``M_b`` and
  ``J*[:, j] = [v_x - X_0 - p_z X_2, v_z - X_1 + p_x X_2, z_y - X_2]``;
* ``det J*`` by LU with partial pivoting.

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


@_jit
def _jstar_one(q, A0, A1, A2, t_prev, axes, masses, coms, inertias, t_ee, planar, out, R, p, z, rc, Ic, Pm, Lm, v3, m33):
    """J* of one configuration into ``out`` (m, n). Work arrays: R, Ic (n+1,3,3), p, z,
    rc (n+1,3), Pm, Lm (n,3), v3 (3, 3), m33 (2, 3, 3)."""
    n = q.shape[0]
    for i in range(3):
        p[0, i] = 0.0
        rc[0, i] = coms[0, i]
        for j in range(3):
            R[0, i, j] = 1.0 if i == j else 0.0
            Ic[0, i, j] = inertias[0, i, j]
    for k in range(n):
        c, s = np.cos(q[k]), np.sin(q[k])
        for i in range(3):
            acc = p[k, i]
            for j in range(3):
                acc += R[k, i, j] * t_prev[k, j]
            p[k + 1, i] = acc
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for l in range(3):
                    acc += R[k, i, l] * (A0[k, l, j] + c * A1[k, l, j] + s * A2[k, l, j])
                R[k + 1, i, j] = acc
        for i in range(3):
            acc = 0.0
            acc2 = p[k + 1, i]
            for j in range(3):
                acc += R[k + 1, i, j] * axes[k, j]
                acc2 += R[k + 1, i, j] * coms[k + 1, j]
            z[k + 1, i] = acc
            rc[k + 1, i] = acc2
        # Ic = R I R^T
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for a in range(3):
                    ra = 0.0
                    for b in range(3):
                        ra += inertias[k + 1, a, b] * R[k + 1, j, b]
                    acc += R[k + 1, i, a] * ra
                Ic[k + 1, i, j] = acc
    pe, H = v3[0], v3[1]
    IO, Icc = m33[0], m33[1]
    H[:] = 0.0
    IO[:, :] = 0.0
    for i in range(3):
        acc = p[n, i]
        for j in range(3):
            acc += R[n, i, j] * t_ee[j]
        pe[i] = acc
    # Tip-to-root sums: mass M, first moment H, inertia about the origin of S (I_O).
    M = 0.0
    for k in range(n, -1, -1):
        mk = masses[k]
        M += mk
        r = rc[k]
        rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
        for i in range(3):
            H[i] += mk * r[i]
            for j in range(3):
                IO[i, j] += Ic[k, i, j] - mk * (r[i] * r[j] - (rr if i == j else 0.0))
        if k >= 1:
            zk, pk = z[k], p[k]
            d0, d1, d2 = H[0] - M * pk[0], H[1] - M * pk[1], H[2] - M * pk[2]
            Pm[k - 1, 0] = zk[1] * d2 - zk[2] * d1
            Pm[k - 1, 1] = zk[2] * d0 - zk[0] * d2
            Pm[k - 1, 2] = zk[0] * d1 - zk[1] * d0
            e0 = zk[1] * pk[2] - zk[2] * pk[1]
            e1 = zk[2] * pk[0] - zk[0] * pk[2]
            e2 = zk[0] * pk[1] - zk[1] * pk[0]
            for i in range(3):
                Lm[k - 1, i] = IO[i, 0] * zk[0] + IO[i, 1] * zk[1] + IO[i, 2] * zk[2]
            Lm[k - 1, 0] -= H[1] * e2 - H[2] * e1
            Lm[k - 1, 1] -= H[2] * e0 - H[0] * e2
            Lm[k - 1, 2] -= H[0] * e1 - H[1] * e0
    if planar:
        # Planar M_b = [[m, 0, h_z], [0, m, -h_x], [h_z, -h_x, I_yy]], inverted by its adjugate.
        a, b_, c_ = M, 0.0, H[2]
        d, e, f = M, -H[0], IO[1, 1]
        i00, i01, i02 = d * f - e * e, c_ * e - b_ * f, b_ * e - c_ * d
        i11, i12, i22 = a * f - c_ * c_, b_ * c_ - a * e, a * d - b_ * b_
        det = a * i00 + b_ * i01 + c_ * i02
        for j in range(n):
            r0, r1, r2 = Pm[j, 0], Pm[j, 2], Lm[j, 1]
            x0 = (i00 * r0 + i01 * r1 + i02 * r2) / det
            x1 = (i01 * r0 + i11 * r1 + i12 * r2) / det
            x2 = (i02 * r0 + i12 * r1 + i22 * r2) / det
            zj, pj = z[j + 1], p[j + 1]
            dx, dy, dz = pe[0] - pj[0], pe[1] - pj[1], pe[2] - pj[2]
            vx = zj[1] * dz - zj[2] * dy
            vz = zj[0] * dy - zj[1] * dx
            out[0, j] = vx - (x0 + pe[2] * x2)
            out[1, j] = vz - (x1 - pe[0] * x2)
            out[2, j] = zj[1] - x2
        return
    # Spatial: system CoM c, inertia about it I_c = I_O + m skew(c)^2.
    c0, c1, c2 = H[0] / M, H[1] / M, H[2] / M
    cc = c0 * c0 + c1 * c1 + c2 * c2
    cv = (c0, c1, c2)
    for i in range(3):
        for j in range(3):
            Icc[i, j] = IO[i, j] + M * (cv[i] * cv[j] - (cc if i == j else 0.0))
    a, b_, c_ = Icc[0, 0], Icc[0, 1], Icc[0, 2]
    d, e, f = Icc[1, 1], Icc[1, 2], Icc[2, 2]
    i00, i01, i02 = d * f - e * e, c_ * e - b_ * f, b_ * e - c_ * d
    i11, i12, i22 = a * f - c_ * c_, b_ * c_ - a * e, a * d - b_ * b_
    det = a * i00 + b_ * i01 + c_ * i02
    for j in range(n):
        P0, P1, P2 = Pm[j, 0], Pm[j, 1], Pm[j, 2]
        r0 = Lm[j, 0] - (c1 * P2 - c2 * P1)
        r1 = Lm[j, 1] - (c2 * P0 - c0 * P2)
        r2 = Lm[j, 2] - (c0 * P1 - c1 * P0)
        w0 = -(i00 * r0 + i01 * r1 + i02 * r2) / det
        w1 = -(i01 * r0 + i11 * r1 + i12 * r2) / det
        w2 = -(i02 * r0 + i12 * r1 + i22 * r2) / det
        vb0 = c1 * w2 - c2 * w1 - P0 / M
        vb1 = c2 * w0 - c0 * w2 - P1 / M
        vb2 = c0 * w1 - c1 * w0 - P2 / M
        zj, pj = z[j + 1], p[j + 1]
        dx, dy, dz = pe[0] - pj[0], pe[1] - pj[1], pe[2] - pj[2]
        out[0, j] = vb0 + (w1 * pe[2] - w2 * pe[1]) + (zj[1] * dz - zj[2] * dy)
        out[1, j] = vb1 + (w2 * pe[0] - w0 * pe[2]) + (zj[2] * dx - zj[0] * dz)
        out[2, j] = vb2 + (w0 * pe[1] - w1 * pe[0]) + (zj[0] * dy - zj[1] * dx)
        out[3, j] = w0 + zj[0]
        out[4, j] = w1 + zj[1]
        out[5, j] = w2 + zj[2]


@_jit
def _det_lu(A):
    """Determinant of a small square matrix by LU with partial pivoting (overwrites ``A``)."""
    m = A.shape[0]
    det = 1.0
    for k in range(m):
        piv = k
        big = abs(A[k, k])
        for i in range(k + 1, m):
            if abs(A[i, k]) > big:
                big, piv = abs(A[i, k]), i
        if piv != k:
            for j in range(m):
                A[k, j], A[piv, j] = A[piv, j], A[k, j]
            det = -det
        d = A[k, k]
        det *= d
        if d == 0.0:
            return 0.0
        for i in range(k + 1, m):
            f = A[i, k] / d
            for j in range(k + 1, m):
                A[i, j] -= f * A[k, j]
    return det


@_jit
def _batch(Q, A0, A1, A2, t_prev, axes, masses, coms, inertias, t_ee, planar, J, dets, want_det):
    B, n = Q.shape
    R = np.empty((n + 1, 3, 3))
    p = np.empty((n + 1, 3))
    z = np.zeros((n + 1, 3))
    rc = np.empty((n + 1, 3))
    Ic = np.empty((n + 1, 3, 3))
    m = 3 if planar else 6
    work = np.empty((m, n))
    Pm = np.empty((n, 3))
    Lm = np.empty((n, 3))
    v3 = np.empty((3, 3))
    m33 = np.empty((2, 3, 3))
    for b in range(B):
        out = J[b] if J.shape[0] == B else work
        _jstar_one(Q[b], A0, A1, A2, t_prev, axes, masses, coms, inertias, t_ee, planar, out, R, p, z, rc, Ic, Pm, Lm, v3, m33)
        if want_det:
            if J.shape[0] == B:
                work[:, :] = out
            dets[b] = _det_lu(work)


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
