"""Kinematics and dynamics of the free-floating robot, generic over the scalar type.

Every function takes ``q`` of shape ``(*batch, n)`` as a float array, an ``Interval`` or a
``TaylorModel`` and uses only ``+ - * @``, indexing and ``smap_core.arith.algebra``; so the
certified engine evaluates these very functions on boxes. Frames and units follow
``docs/conventions.md``: all quantities are expressed in the spacecraft frame ``S``
(spacecraft at identity); twists are ``(v, w)``.

Paper equations (Calzolari, Lampariello, Giordano, RSS 2020):

* eq. (3)-(4): ``M_b``, ``M_bm`` — system inertia about the base and base-arm coupling;
* eq. (5): ``J_b``, ``J_m`` — end-effector twist from base twist and joint rates;
* eq. (6): base twist under zero momentum, ``M_b nu_b = -M_bm qdot``;
* eq. (8): ``J* = J_m - J_b M_b^-1 M_bm``;
* eq. (9)-(11): the inverse chain, ``M_ee``, ``M_em``, ``J* = -M_ee^-1 M_em``;
* the block matrix ``A = [[M_b, M_bm], [J_b, J_m]]`` of the criteria ``pa*``, ``det A = det M_b det J*``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from smap_core.arith import algebra as alg
from smap_core.robot.model import PLANAR_XZ_INDICES, ChainModel

_E = np.zeros((3, 3, 3))
_E[0, 2, 1], _E[0, 1, 2] = 1.0, -1.0
_E[1, 0, 2], _E[1, 2, 0] = 1.0, -1.0
_E[2, 1, 0], _E[2, 0, 1] = 1.0, -1.0
# skew(v) = sum_k v_k _E[k]


@dataclass(frozen=True)
class SystemMatrices:
    """Eq. (3)-(5) for a batch of configurations (spatial or planar, by the model)."""

    M_b: Any
    """System inertia about the base. Shape: (*batch, b, b), b = 6 (spatial) or 3 (planar)."""
    M_bm: Any
    """Base-arm coupling. Shape: (*batch, b, n)."""
    J_b: Any
    """End-effector twist from base twist. Shape: (*batch, m, b)."""
    J_m: Any
    """End-effector twist from joint rates (fixed base). Shape: (*batch, m, n)."""


@dataclass(frozen=True)
class ChainKinematics:
    """Body and joint placements in ``S`` for a batch of configurations."""

    R: list
    """Body rotations ``R_S_body[k]``, k = 0..n. Each shape: (*batch, 3, 3)."""
    p_joint: list
    """Joint origins (body frame origins) ``p_S_joint[k]``, k = 1..n (index 0 unused). Each (*batch, 3)."""
    z: list
    """Joint axes in ``S``, k = 1..n (index 0 unused). Each (*batch, 3)."""
    r_com: list
    """Body CoMs in ``S``, k = 0..n. Each (*batch, 3)."""
    I_com: list
    """Body inertias about their CoMs, ``S`` axes, k = 0..n. Each (*batch, 3, 3)."""
    p_ee: Any
    """End-effector origin in ``S``. Shape: (*batch, 3)."""
    R_ee: Any
    """End-effector orientation in ``S``. Shape: (*batch, 3, 3)."""


def _matvec(M: Any, v: Any) -> Any:
    if alg.is_float(M) and alg.is_float(v):
        return np.einsum("...ij,...j->...i", M, v)  # twice as fast as matmul on small matrices
    return (M @ v[..., None])[..., 0]


def skew(v: Any) -> Any:
    """``skew(v) @ w == v x w``. Shape: (*batch, 3) -> (*batch, 3, 3)."""
    if alg.is_float(v):
        return np.einsum("...k,kij->...ij", v, _E)
    return v[..., 0, None, None] * _E[0] + v[..., 1, None, None] * _E[1] + v[..., 2, None, None] * _E[2]


def cross(a: Any, b: Any) -> Any:
    """``a x b`` over the last axis: two vectorized products (no product with zeros)."""
    if alg.is_float(a) and alg.is_float(b):
        return np.cross(a, b)
    return a[..., _C1] * b[..., _C2] - a[..., _C2] * b[..., _C1]


_C1, _C2 = np.array([1, 2, 0]), np.array([2, 0, 1])
def _sym(entries: dict[tuple[int, int], Any]) -> Any:
    """A symmetric 3x3 matrix from its upper triangle ``{(i, j): value}``, ``i <= j``."""
    rows = [alg.stack([entries[min(i, j), max(i, j)] for j in range(3)], axis=-1) for i in range(3)]
    return alg.stack(rows, axis=-2)


def _rotate_inertia(R: Any, inertia: np.ndarray) -> Any:
    """``R I R^T`` for a constant symmetric ``I``: the 6 distinct entries only.

    (Per-entry products of ``(*batch,)`` arrays measured faster than one product of
    ``(*batch, 6, 3)``: the small operands stay in cache.)
    """
    if alg.is_float(R):
        return np.einsum("...ij,jk,...lk->...il", R, inertia, R, optimize=True)
    RI = R @ inertia  # a product with a float matrix: no Taylor-model multiplication
    return _sym({(i, j): RI[..., i, 0] * R[..., j, 0] + RI[..., i, 1] * R[..., j, 1] + RI[..., i, 2] * R[..., j, 2] for i in range(3) for j in range(i, 3)})


def chain_kinematics(model: ChainModel, q: Any, *, inertias: bool = True) -> ChainKinematics:
    """Forward kinematics of every body: rotations, joint frames, CoMs and inertias in ``S``.

    ``inertias=False`` leaves ``I_com`` empty (the planar formulas need one row of each).

    Generic types use ``Rot(a, q) = a a^T + (c u + s v) u^T + (c v - s u) v^T`` with
    ``(u, v, a)`` a right-handed orthonormal basis: 12 products per joint, not 27.
    """
    A0, A1, A2 = model.rot_terms
    c, s = alg.cos(q), alg.sin(q)
    batch = tuple(q.shape[:-1])
    R_prev: Any = np.broadcast_to(np.eye(3), batch + (3, 3))
    p_prev: Any = np.zeros(batch + (3,))
    R, p_joint, z = [R_prev], [None], [None]
    for k in range(model.n):
        p_k = p_prev + _matvec(R_prev, model.Ts_prev_joint[k, :3, 3])
        if alg.is_float(c):  # one small GEMM instead of five (*batch, 3, 3) temporaries
            basis = np.stack([np.ones_like(c[..., k]), c[..., k], s[..., k]], axis=-1)
            local = (basis @ np.stack([A0[k], A1[k], A2[k]]).reshape(3, 9)).reshape(batch + (3, 3))
            R_k = R_prev @ local
            z_k = _matvec(R_k, model.axes[k])
        else:
            R_k, z_k = _joint_rotation(model, R_prev, c, s, k)
        R.append(R_k)
        p_joint.append(p_k)
        z.append(z_k)
        R_prev, p_prev = R_k, p_k
    r_com = [np.broadcast_to(model.coms[0], batch + (3,))]
    I_com = [np.broadcast_to(model.inertias[0], batch + (3, 3))] if inertias else []
    for k in range(1, model.n + 1):
        r_com.append(p_joint[k] + _matvec(R[k], model.coms[k]))
        if inertias:
            I_com.append(_rotate_inertia(R[k], model.inertias[k]))
    p_ee = p_joint[-1] + _matvec(R[-1], model.T_last_ee[:3, 3])
    R_ee = R[-1] @ model.T_last_ee[:3, :3]
    return ChainKinematics(R=R, p_joint=p_joint, z=z, r_com=r_com, I_com=I_com, p_ee=p_ee, R_ee=R_ee)


def _joint_rotation(model: ChainModel, R_prev: Any, c: Any, s: Any, k: int) -> tuple[Any, Any]:
    """``(R_k, z_k)``: the rotation of the body after joint ``k`` (0-based) from the one before it,
    ``R_prev T_k Rot(a, q_k)`` by ``a a^T + (c u + s v) u^T + (c v - s u) v^T``, and the joint's axis."""
    U, V = model.axis_bases
    R1 = R_prev @ model.Ts_prev_joint[k, :3, :3]
    x_u, x_v, z_k = _matvec(R1, U[k]), _matvec(R1, V[k]), _matvec(R1, model.axes[k])
    ck, sk = c[..., k, None], s[..., k, None]
    y_u, y_v = ck * x_u + sk * x_v, ck * x_v - sk * x_u
    return z_k[..., :, None] * model.axes[k] + y_u[..., :, None] * U[k] + y_v[..., :, None] * V[k], z_k


def rooted_kinematics(model: ChainModel, q: Any, root: int) -> ChainKinematics:
    """``chain_kinematics`` in the frame of body ``root`` (``0``: the spacecraft, ``S``)
    instead of ``S``: every placement ``F_root^-1 F_k``. Bodies after the root are placed
    forward from it, the bodies before it (the spacecraft last) backward, by the inverse
    joint rotations. The system and its motion are the same, seen from a frame moved by
    the rigid motion ``F_root(q)``: every twist is mapped by its adjoint, of determinant 1,
    so ``det J*`` and ``rank J*`` are those of ``S`` (tested against pinocchio). Each body
    is reached through at most ``max(root, n - root)`` joint rotations instead of up to
    ``n``: Taylor models of ``J*`` over a box accumulate less remainder (a middle root
    proves larger cubes: docs/certify.md). Spatial chains only. ``root = 0`` gives
    ``chain_kinematics`` (the same operations).
    """
    n = model.n
    if root == 0:
        return chain_kinematics(model, q)
    if not 0 < root <= n or model.motion != "spatial":
        raise ValueError(f"root must be a body 0..{n} of a spatial chain, got {root}")
    U, V = model.axis_bases
    c, s = alg.cos(q), alg.sin(q)
    batch = tuple(q.shape[:-1])
    R: list = [None] * (n + 1)
    p: list = [None] * (n + 1)
    z: list = [None] * (n + 1)
    R[root] = np.broadcast_to(np.eye(3), batch + (3, 3))
    p[root] = np.zeros(batch + (3,))
    for k in range(root + 1, n + 1):  # forward, as chain_kinematics: F_k = F_k-1 T_k Rot_k
        p[k] = p[k - 1] + _matvec(R[k - 1], model.Ts_prev_joint[k - 1, :3, 3])
        R[k], z[k] = _joint_rotation(model, R[k - 1], c, s, k - 1)
    for k in range(root, 0, -1):  # backward: F_k-1 = F_k Rot_k^T T_k^-1
        i = k - 1
        M = R[k]
        m_u, m_v, m_a = _matvec(M, U[i]), _matvec(M, V[i]), _matvec(M, model.axes[i])
        ck, sk = c[..., i, None], s[..., i, None]
        a_u, a_v = ck * m_u - sk * m_v, sk * m_u + ck * m_v  # M Rot_k^T = m_a a^T + a_u u^T + a_v v^T
        R1 = m_a[..., :, None] * model.axes[i] + a_u[..., :, None] * U[i] + a_v[..., :, None] * V[i]
        R[k - 1] = R1 @ model.Ts_prev_joint[i, :3, :3].T
        p[k - 1] = p[k] - _matvec(R[k - 1], model.Ts_prev_joint[i, :3, 3])
        z[k] = m_a  # the axis is fixed by its own rotation: R_k a = R_k-1 T_k a
    r_com = [p[k] + _matvec(R[k], model.coms[k]) for k in range(n + 1)]
    I_com = [_rotate_inertia(R[k], model.inertias[k]) for k in range(n + 1)]
    p_ee = p[n] + _matvec(R[n], model.T_last_ee[:3, 3])
    return ChainKinematics(R=R, p_joint=[None] + p[1:], z=z, r_com=r_com, I_com=I_com, p_ee=p_ee,
                           R_ee=R[n] @ model.T_last_ee[:3, :3])


def _block(rows: list[list[Any]]) -> Any:
    return alg.concatenate([alg.concatenate(row, axis=-1) for row in rows], axis=-2)


def _eye(batch: tuple[int, ...], scale: float = 1.0) -> np.ndarray:
    return np.broadcast_to(scale * np.eye(3), batch + (3, 3))


def _planar(X: Any, rows: bool, cols: bool) -> Any:
    idx = np.array(PLANAR_XZ_INDICES)
    if rows:
        X = X[..., idx, :]
    if cols:
        X = X[..., :, idx]
    return X


def _spatial_inertia(mass: float, first: Any, inertia: Any, batch: tuple[int, ...]) -> Any:
    """``[[m I, -skew(h)], [skew(h), I_O]]`` for total mass, first moment ``h`` and inertia about the point."""
    S = skew(first)
    return _block([[_eye(batch, mass), -S], [S, inertia]])


@dataclass(frozen=True)
class MomentumTerms:
    """Ingredients of ``M_b`` and ``M_bm``: totals and per-joint sub-chain momenta."""

    mass: float
    first: Any
    """Total first moment ``sum m_k r_k`` about the origin of ``S``. Shape: (*batch, 3)."""
    inertia_O: Any
    """Total inertia about the origin of ``S``. Shape: (*batch, 3, 3)."""
    P: list
    """Per joint j: linear momentum of the sub-chain moved by joint j at unit rate. Each (*batch, 3)."""
    L: list
    """Per joint j: its angular momentum about the origin of ``S``. Each (*batch, 3)."""
    kin: ChainKinematics


def skew_squared(v: Any) -> Any:
    """``skew(v) @ skew(v) = v v^T - |v|^2 I`` without a matrix product. Shape: (*batch, 3, 3)."""
    if alg.is_float(v):
        outer = v[..., :, None] * v[..., None, :]
        sq = outer[..., 0, 0] + outer[..., 1, 1] + outer[..., 2, 2]
        return outer - sq[..., None, None] * np.eye(3)
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    s0, s1, s2 = v0 * v0, v1 * v1, v2 * v2
    return _sym({(0, 0): -(s1 + s2), (1, 1): -(s0 + s2), (2, 2): -(s0 + s1), (0, 1): v0 * v1, (0, 2): v0 * v2, (1, 2): v1 * v2})


def momentum_terms(model: ChainModel, q: Any, kin: ChainKinematics | None = None) -> MomentumTerms:
    """``M_bm[:, j] = [P_j; L_j]``: momentum of the sub-chain ``k >= j`` moved by joint ``j`` at unit rate.

    ``P_j = z_j x (h_j - m_j p_j)`` and ``L_j = I_O^(j) z_j - h_j x (z_j x p_j)`` with the
    tip-to-root sums ``m_j``, ``h_j = sum m_k r_k`` and ``I_O^(j)`` (inertia about the origin).
    """
    kin = kin or chain_kinematics(model, q)
    n, m = model.n, model.masses
    first = [m[k] * kin.r_com[k] for k in range(n + 1)]
    inertia_O = [kin.I_com[k] - m[k] * skew_squared(kin.r_com[k]) for k in range(n + 1)]
    M_j, H_j, I_j = [0.0] * (n + 2), [None] * (n + 2), [None] * (n + 2)
    for k in range(n, -1, -1):
        M_j[k] = M_j[k + 1] + m[k]
        H_j[k] = first[k] if H_j[k + 1] is None else H_j[k + 1] + first[k]
        I_j[k] = inertia_O[k] if I_j[k + 1] is None else I_j[k + 1] + inertia_O[k]
    P, L = [], []
    for j in range(1, n + 1):
        z, p = kin.z[j], kin.p_joint[j]
        P.append(cross(z, H_j[j] - M_j[j] * p))
        L.append(_matvec(I_j[j], z) - cross(H_j[j], cross(z, p)))
    return MomentumTerms(mass=float(M_j[0]), first=H_j[0], inertia_O=I_j[0], P=P, L=L, kin=kin)


def system_matrices(model: ChainModel, q: Any, kin: ChainKinematics | None = None) -> SystemMatrices:
    """``M_b``, ``M_bm`` (eq. 3-4) and ``J_b``, ``J_m`` (eq. 5), base twist at the origin of ``S``."""
    if model.motion == "planar-xz":
        return planar_system_matrices(model, q, kin)
    mt = momentum_terms(model, q, kin)
    kin = mt.kin
    batch = tuple(q.shape[:-1])
    M_b = _spatial_inertia(mt.mass, mt.first, mt.inertia_O, batch)
    M_bm = alg.stack([alg.concatenate([P, L], axis=-1) for P, L in zip(mt.P, mt.L)], axis=-1)
    J_m = alg.stack([alg.concatenate([cross(kin.z[j], kin.p_ee - kin.p_joint[j]), kin.z[j]], axis=-1) for j in range(1, model.n + 1)], axis=-1)
    J_b = _block([[_eye(batch), -skew(kin.p_ee)], [np.zeros(batch + (3, 3)), _eye(batch)]])
    return SystemMatrices(M_b, M_bm, J_b, J_m)


def planar_system_matrices(model: ChainModel, q: Any, kin: ChainKinematics | None = None) -> SystemMatrices:
    """Planar x-z ``M_b``, ``M_bm``, ``J_b``, ``J_m``: rows/columns ``(v_x, v_z, w_y)`` of eq. 3-5.

    The same entries as the spatial formulas restricted to those rows and columns, computed
    without the ones the restriction drops: of each body's inertia about the origin only
    row y is needed (``I_yy`` for ``M_b``, row y times ``z_j`` for ``L_y``), of the momenta
    ``P_x, P_z, L_y``, of the end-effector twist ``v_x, v_z, w_y``. Nothing assumes the
    model to be exactly planar: it is the restriction, in about half the operations
    (``tests/robot/test_dynamics.py`` checks it against the spatial formulas). With
    ``p = p_ee``, ``h`` the first moment and ``m`` the total mass::

        M_b = [[m, 0, h_z], [0, m, -h_x], [h_z, -h_x, I_yy]]
        J_b = [[1, 0, p_z], [0, 1, -p_x], [0, 0, 1]]
    """
    kin = kin or chain_kinematics(model, q, inertias=False)
    n, masses = model.n, model.masses
    batch = tuple(q.shape[:-1])
    # Row y of each body's inertia about the origin: (R I R^T)[1, :] - m (r r^T - |r|^2 I)[1, :].
    rows = []
    for k in range(n + 1):
        r = kin.r_com[k]
        rx, ry, rz = r[..., 0], r[..., 1], r[..., 2]
        mk = masses[k]
        if k == 0:
            inertia_row = [np.broadcast_to(model.inertias[0][1, j], batch) for j in range(3)]
        else:
            R, I = kin.R[k], model.inertias[k]
            Ry = [R[..., 1, a] for a in range(3)]
            RI = [Ry[0] * I[0, b] + Ry[1] * I[1, b] + Ry[2] * I[2, b] for b in range(3)]
            inertia_row = [RI[0] * R[..., j, 0] + RI[1] * R[..., j, 1] + RI[2] * R[..., j, 2] for j in range(3)]
        my = mk * ry
        rows.append([inertia_row[0] - my * rx, inertia_row[1] + mk * (rx * rx + rz * rz), inertia_row[2] - my * rz])
    # Tip-to-root sums over k >= j: mass, first moment, inertia row y.
    M_j, H_j, Y_j = [0.0] * (n + 2), [None] * (n + 2), [None] * (n + 2)
    for k in range(n, -1, -1):
        M_j[k] = M_j[k + 1] + masses[k]
        first = masses[k] * kin.r_com[k]
        H_j[k] = first if H_j[k + 1] is None else H_j[k + 1] + first
        Y_j[k] = rows[k] if Y_j[k + 1] is None else [a + b for a, b in zip(Y_j[k + 1], rows[k])]
    p_e = kin.p_ee
    pex, pez = p_e[..., 0], p_e[..., 2]
    P_x, P_z, L_y, v_x, v_z, w_y = [], [], [], [], [], []
    for j in range(1, n + 1):
        z, p, H = kin.z[j], kin.p_joint[j], H_j[j]
        zx, zy, zz = z[..., 0], z[..., 1], z[..., 2]
        px, py, pz = p[..., 0], p[..., 1], p[..., 2]
        Hx, Hz = H[..., 0], H[..., 2]
        d = H - M_j[j] * p
        dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
        P_x.append(zy * dz - zz * dy)
        P_z.append(zx * dy - zy * dx)
        e_x, e_z = zy * pz - zz * py, zx * py - zy * px  # z x p
        Y = Y_j[j]
        L_y.append(Y[0] * zx + Y[1] * zy + Y[2] * zz - (Hz * e_x - Hx * e_z))
        ex, ey, ez = pex - px, p_e[..., 1] - py, pez - pz
        v_x.append(zy * ez - zz * ey)
        v_z.append(zx * ey - zy * ex)
        w_y.append(zy)
    m = float(M_j[0])
    hx, hz = H_j[0][..., 0], H_j[0][..., 2]
    zero, one = np.zeros(batch), np.ones(batch)
    row = lambda items: alg.stack(items, axis=-1)  # noqa: E731
    M_b = alg.stack([row([m * one, zero, hz]), row([zero, m * one, -hx]), row([hz, -hx, Y_j[0][1]])], axis=-2)
    M_bm = alg.stack([row(P_x), row(P_z), row(L_y)], axis=-2)
    J_b = alg.stack([row([one, zero, pez]), row([zero, one, -pex]), row([zero, zero, one])], axis=-2)
    J_m = alg.stack([row(v_x), row(v_z), row(w_y)], axis=-2)
    return SystemMatrices(M_b, M_bm, J_b, J_m)


def inverse_chain_matrices(model: ChainModel, q: Any, kin: ChainKinematics | None = None) -> tuple[Any, Any]:
    """``M_ee`` and ``M_em`` of the inverse chain (eq. 9-10), about the end-effector origin.

    Body ``k`` moves with the end-effector twist transported to it, minus the joints
    between it and the end effector (``j > k``). ``M_em[:, j]`` is minus the momentum
    (about ``p_ee``) of the base-side sub-chain ``k < j`` rotating at unit rate about joint ``j``.
    Then ``J* = -M_ee^-1 M_em`` (eq. 11) and ``det J* = -det(M_ee)^-1 det(M_em)`` (eq. 13,
    up to the sign convention of odd dimensions).
    """
    kin = kin or chain_kinematics(model, q)
    batch = tuple(q.shape[:-1])
    n, m = model.n, model.masses
    rho = [kin.r_com[k] - kin.p_ee for k in range(n + 1)]
    first = [m[k] * rho[k] for k in range(n + 1)]
    inertia_e = [kin.I_com[k] - m[k] * skew_squared(rho[k]) for k in range(n + 1)]
    # Root-to-tip sums over k < j.
    N_j, G_j, I_j = [0.0] * (n + 1), [None] * (n + 1), [None] * (n + 1)
    for j in range(1, n + 1):
        N_j[j] = N_j[j - 1] + m[j - 1]
        G_j[j] = first[j - 1] if G_j[j - 1] is None else G_j[j - 1] + first[j - 1]
        I_j[j] = inertia_e[j - 1] if I_j[j - 1] is None else I_j[j - 1] + inertia_e[j - 1]
    G_all = G_j[n] + first[n]
    I_all = I_j[n] + inertia_e[n]
    M_ee = _spatial_inertia(float(np.sum(m)), G_all, I_all, batch)
    cols = []
    for j in range(1, n + 1):
        z, delta = kin.z[j], kin.p_joint[j] - kin.p_ee
        P = -cross(z, G_j[j] - N_j[j] * delta)
        L = -(_matvec(I_j[j], z) - cross(G_j[j], cross(z, delta)))
        cols.append(alg.concatenate([P, L], axis=-1))
    M_em = alg.stack(cols, axis=-1)
    if model.motion == "planar-xz":
        return _planar(M_ee, True, True), _planar(M_em, True, False)
    return M_ee, M_em


def a_matrix(model: ChainModel, q: Any, kin: ChainKinematics | None = None) -> Any:
    """``A = [[M_b, M_bm], [J_b, J_m]]`` (the block matrix of the ``pa*`` criteria): ``det A = det(M_b) det(J*)``, ``det M_b > 0``.

    By the Schur complement, A is regular exactly where J* is; A needs no inverse inside a box.
    Shape: (*batch, b + m, b + n).
    """
    sm = system_matrices(model, q, kin)
    return _block([[sm.M_b, sm.M_bm], [sm.J_b, sm.J_m]])


def inverse3(M: Any) -> Any:
    """Inverse of a batch of 3x3 matrices by the adjugate, generic over the scalar type.

    For intervals and Taylor models it encloses the inverse wherever the determinant's
    enclosure excludes 0 (else the enclosure is unbounded). Shape: (*batch, 3, 3).
    """
    a = [[M[..., i, j] for j in range(3)] for i in range(3)]
    cof = [[a[(i + 1) % 3][(j + 1) % 3] * a[(i + 2) % 3][(j + 2) % 3] - a[(i + 1) % 3][(j + 2) % 3] * a[(i + 2) % 3][(j + 1) % 3] for j in range(3)] for i in range(3)]
    det = a[0][0] * cof[0][0] + a[0][1] * cof[0][1] + a[0][2] * cof[0][2]
    inv_det = alg.reciprocal(det)
    rows = [alg.stack([cof[j][i] * inv_det for j in range(3)], axis=-1) for i in range(3)]  # adj = cof^T
    return alg.stack(rows, axis=-2)


def generalized_jacobian(model: ChainModel, q: Any, *, root: int = 0) -> Any:
    """J* (eq. 8), generic over the scalar type, with no general matrix inverse.

    ``root``: the body whose frame the twists are expressed in (``rooted_kinematics``; 0:
    ``S``, the spacecraft); any root gives the same ``det J*`` and ``rank J*``.

    Spatial: ``M_b^-1`` in closed form by its block structure (only the 3x3 inertia about
    the system CoM, ``I_c``, is inverted); planar: the 3x3 planar ``M_b`` is inverted.
    Spatial derivation: with the system CoM ``c = h / m`` and ``I_c`` the inertia about
    it, ``M_b nu_b = -[P; L]`` gives ``w_b = -I_c^-1 (L - c x P)`` and
    ``v_b = c x w_b - P / m``; then ``J* = [v_b + w_b x p_e + J_m^v; w_b + z]`` column by
    column. ``smap_core.robot.float_kernels`` compiles the same closed form for float batches.
    Shape: (*batch, m, n).
    """
    if model.motion != "spatial":
        sm = system_matrices(model, q)
        return sm.J_m - sm.J_b @ (inverse3(sm.M_b) @ sm.M_bm)
    mt = momentum_terms(model, q, rooted_kinematics(model, q, root) if root else None)
    kin = mt.kin
    c = mt.first * (1.0 / mt.mass)
    I_c_inv = inverse3(mt.inertia_O + mt.mass * skew_squared(c))
    cols = []
    for j in range(model.n):
        P, L, z, p = mt.P[j], mt.L[j], kin.z[j + 1], kin.p_joint[j + 1]
        w_b = -_matvec(I_c_inv, L - cross(c, P))
        v_b = cross(c, w_b) - P * (1.0 / mt.mass)
        v_e = v_b + cross(w_b, kin.p_ee) + cross(z, kin.p_ee - p)
        cols.append(alg.concatenate([v_e, w_b + z], axis=-1))
    return alg.stack(cols, axis=-1)


# --- float-only compositions (the certified criteria compose their own inverses) -----------


def generalized_jacobian_eq11(model: ChainModel, q: np.ndarray) -> np.ndarray:
    """``J* = -M_ee^-1 M_em`` (eq. 11). Shape: (*batch, m, n)."""
    M_ee, M_em = inverse_chain_matrices(model, q)
    return -np.linalg.solve(M_ee, M_em)


def base_twist(model: ChainModel, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """Spacecraft twist ``nu_b = -M_b^-1 M_bm qdot`` under zero momentum (eq. 6).

    Always returned as a 6-vector ``(v, w)`` in ``S``; planar robots fill (v_x, v_z, w_y).
    Shape: (*batch, 6).
    """
    sm = system_matrices(model, q)
    nu = -np.linalg.solve(sm.M_b, (sm.M_bm @ qdot[..., None]))[..., 0]
    if model.motion == "planar-xz":
        out = np.zeros(nu.shape[:-1] + (6,))
        out[..., list(PLANAR_XZ_INDICES)] = nu
        return out
    return nu
