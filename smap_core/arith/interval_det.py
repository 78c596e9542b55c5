"""Rigorous sign of the determinant of interval matrices: compiled Gaussian elimination.

:func:`det_sign` is interval Gaussian elimination with partial pivoting on the
midpoints, one matrix at a time in one compiled (numba) loop: ``det`` lies in ``parity *
prod(pivots)``, so where every pivot interval excludes 0 the sign is proven. It runs the
very operations of ``smap_core.engine.probes.det_sign`` (the vectorized reference: the
same pivot choice, ``numpy.argmax`` semantics included, and the interval ``/``, ``*``,
``-`` of ``smap_core.arith.interval_kernels``, which are bit-identical to the numpy
interval kernels), so its results are the reference's, bit for bit
(``tests/arith/test_interval_det.py``); it stops a matrix at its first pivot that may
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


@ik._jit
def _det_sign(lo, hi, out):  # pragma: no cover - compiled
    K, d, _ = lo.shape
    for b in range(K):
        sign = 1
        known = True
        for k in range(d):
            piv = k
            best = -1.0
            for i in range(k, d):
                v = abs(0.5 * (lo[b, i, k] + hi[b, i, k]))
                if v != v:  # numpy.argmax: the first NaN wins
                    piv = i
                    break
                if v > best:
                    best = v
                    piv = i
            if piv != k:
                sign = -sign
                for j in range(d):
                    t = lo[b, k, j]
                    lo[b, k, j] = lo[b, piv, j]
                    lo[b, piv, j] = t
                    t = hi[b, k, j]
                    hi[b, k, j] = hi[b, piv, j]
                    hi[b, piv, j] = t
            plo = lo[b, k, k]
            phi = hi[b, k, k]
            if not (plo > 0.0 or phi < 0.0):
                known = False
                break
            if phi < 0.0:
                sign = -sign
            if k == d - 1:
                break
            for i in range(k + 1, d):
                if lo[b, i, k] == 0.0 and hi[b, i, k] == 0.0:
                    continue  # a zero multiplier: row i is unchanged, exactly
                cl, ch = ik._div1(lo[b, i, k], hi[b, i, k], plo, phi)
                for j in range(k + 1, d):
                    if lo[b, k, j] == 0.0 and hi[b, k, j] == 0.0:
                        continue  # minus [cl, ch] * 0: unchanged, exactly
                    ml, mh = ik._mul1(cl, ch, lo[b, k, j], hi[b, k, j])
                    lo[b, i, j], hi[b, i, j] = ik._sub1(lo[b, i, j], hi[b, i, j], ml, mh)
        out[b] = sign if known else 0


def det_sign(A: Interval) -> np.ndarray:
    """Rigorous sign of det of every member of a batch of interval matrices ``(K, d, d)``:
    +1 or -1 where every pivot interval excludes 0, else 0 (unknown). Shape ``(K,)``, int8."""
    lo = np.array(A.lo, dtype=np.float64, order="C", copy=True)
    hi = np.array(A.hi, dtype=np.float64, order="C", copy=True)
    if lo.ndim != 3 or lo.shape[1] != lo.shape[2]:
        raise ValueError(f"det_sign: expected interval matrices of shape (K, d, d), got {lo.shape}")
    out = np.zeros(lo.shape[0], dtype=np.int8)
    _det_sign(lo, hi, out)
    return out
