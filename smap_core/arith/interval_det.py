"""Rigorous sign of the determinant of interval matrices: compiled Gaussian elimination.

:func:`det_sign` is interval Gaussian elimination with partial pivoting on the
midpoints, up to ``LANES`` matrices side by side in one compiled (numba) loop: ``det``
lies in ``parity * prod(pivots)``, so where every pivot interval excludes 0 the sign is
proven. Each matrix runs the
very operations of ``smap_core.engine.probes.det_sign`` (the vectorized reference: the
same pivot choice, ``numpy.argmax`` semantics included, and the interval ``/``, ``*``,
``-`` of ``smap_core.arith.interval_kernels``, which are bit-identical to the numpy
interval kernels), so its results are the reference's, bit for bit
(``tests/arith/test_interval_det.py``); a matrix is done at its first pivot that may
vanish (the answer is then 0 whatever follows). Both leave an entry exactly as it is
where its multiplier or its row entry is exactly ``[0, 0]`` (the update subtracts an exact
zero): the point matrices ``[[M_b, M_bm], [J_b, J_m]]`` of the proofs of singularity have
many structural zeros, and rounding each update of them outward had filled the
elimination with tiny intervals, several times slower.
"""

from __future__ import annotations

import numpy as np

from smap_core.arith import interval_kernels as ik
from smap_core.arith.interval import Interval

__all__ = ["det_sign"]


LANES = 16
"""Matrices per pass of :func:`_det_sign_lanes` (its work arrays, two ``(d, d, LANES)``,
stay in the core's first-level cache for ``d = 12``; 1.3x the speed of one matrix at a
time on the 12x12 ``A`` of the proofs of singularity, 4.07 against 3.06 us)."""


@ik._jit
def _det_sign_lanes(lo, hi, out):  # pragma: no cover - compiled
    """The signs of ``K`` matrices ``lo, hi (K, d, d)`` into ``out (K,)``, up to ``LANES``
    of them side by side, the lane axis last (fewer lanes for a smaller batch). Each lane
    runs the operations of ``probes.det_sign`` on its matrix in their order (its pivot
    choice, its row swaps; an entry is left as it is where its multiplier or its row entry
    is exactly ``[0, 0]``), so its sign is the reference's. A lane whose pivot may vanish
    is done (its sign 0); what it computes afterwards is not read. The loops over the
    lanes compute every lane and keep the result where the lane's own test says so, so
    the compiler vectorizes them."""
    K, d, _ = lo.shape
    L = max(1, min(LANES, K))  # a run-time trip count (as the float kernels' lanes)
    WL = np.empty((d, d, L))
    WH = np.empty((d, d, L))
    sign = np.empty(L, dtype=np.int64)
    alive = np.empty(L, dtype=np.bool_)
    piv = np.empty(L, dtype=np.int64)
    best = np.empty(L)
    nan_seen = np.empty(L, dtype=np.bool_)
    plo = np.empty(L)
    phi = np.empty(L)
    cl = np.empty(L)
    ch = np.empty(L)
    zero = np.empty(L, dtype=np.bool_)
    for start in range(0, K, L):
        m = min(L, K - start)
        for i in range(d):
            for j in range(d):
                for l in range(L):
                    b = start + l if l < m else start  # lanes past the end repeat the first matrix
                    WL[i, j, l] = lo[b, i, j]
                    WH[i, j, l] = hi[b, i, j]
        for l in range(L):
            sign[l] = 1
            alive[l] = True
        for k in range(d):
            for l in range(L):
                piv[l] = k
                best[l] = -1.0
                nan_seen[l] = False
            for i in range(k, d):
                for l in range(L):
                    if not nan_seen[l]:
                        v = abs(0.5 * (WL[i, k, l] + WH[i, k, l]))
                        if v != v:  # numpy.argmax: the first NaN wins
                            piv[l] = i
                            nan_seen[l] = True
                        elif v > best[l]:
                            best[l] = v
                            piv[l] = i
            for l in range(L):
                r = piv[l]
                if r != k:
                    sign[l] = -sign[l]
                    for j in range(d):
                        t = WL[k, j, l]
                        WL[k, j, l] = WL[r, j, l]
                        WL[r, j, l] = t
                        t = WH[k, j, l]
                        WH[k, j, l] = WH[r, j, l]
                        WH[r, j, l] = t
            n_alive = 0
            for l in range(L):
                a = WL[k, k, l]
                c = WH[k, k, l]
                if not (a > 0.0 or c < 0.0):
                    alive[l] = False
                if alive[l]:
                    n_alive += 1
                    if c < 0.0:
                        sign[l] = -sign[l]
                plo[l] = a
                phi[l] = c
            if n_alive == 0 or k == d - 1:
                break
            for i in range(k + 1, d):
                for l in range(L):
                    zero[l] = WL[i, k, l] == 0.0 and WH[i, k, l] == 0.0  # a zero multiplier: row i is unchanged, exactly
                    cl[l], ch[l] = ik._div1(WL[i, k, l], WH[i, k, l], plo[l], phi[l])
                for j in range(k + 1, d):
                    for l in range(L):
                        rl = WL[k, j, l]
                        rh = WH[k, j, l]
                        ml, mh = ik._mul1(cl[l], ch[l], rl, rh)
                        nl, nh = ik._sub1(WL[i, j, l], WH[i, j, l], ml, mh)
                        keep = zero[l] or (rl == 0.0 and rh == 0.0)  # minus [cl, ch] * 0: unchanged, exactly
                        WL[i, j, l] = WL[i, j, l] if keep else nl
                        WH[i, j, l] = WH[i, j, l] if keep else nh
        for l in range(m):
            out[start + l] = sign[l] if alive[l] else 0


def det_sign(A: Interval) -> np.ndarray:
    """Rigorous sign of det of every member of a batch of interval matrices ``(K, d, d)``:
    +1 or -1 where every pivot interval excludes 0, else 0 (unknown). Shape ``(K,)``, int8."""
    lo = np.array(A.lo, dtype=np.float64, order="C", copy=True)
    hi = np.array(A.hi, dtype=np.float64, order="C", copy=True)
    if lo.ndim != 3 or lo.shape[1] != lo.shape[2]:
        raise ValueError(f"det_sign: expected interval matrices of shape (K, d, d), got {lo.shape}")
    out = np.zeros(lo.shape[0], dtype=np.int8)
    if lo.shape[0]:
        _det_sign_lanes(lo, hi, out)
    return out
