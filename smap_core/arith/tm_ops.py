"""The scalar Taylor-model operations of the compiled kernels (``smap_core.arith.tm_kernels``).

Products, sums, negations, sums and products with a float constant, constants and the
summary of a slot (upper bounds of its degree sums ``D_0 .. D_3`` and ``norm``), on one
block of ``m`` boxes: ``C (slots, P, K)`` coefficients, ``RL``, ``RH (slots, K)`` remainder
bounds, ``S (slots, 5, K)`` the summaries. ``tm_kernels`` documents the representation,
the guarantee and the rounding rules; its tape and its elimination call these. Every
bound is moved with ``rounding``'s scalar forms (``up1``, ``down1``), compiled here.
"""

from __future__ import annotations

import numba
from smap_core import _kernel_cache  # noqa: F401  (before any kernel: the kernel cache's place, the CPU)

from smap_core.arith import rounding as rnd

_jit = numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
_inline = numba.njit(fastmath=False, error_model="numpy", inline="always")
_op = numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
# Scalar helpers are inlined at numba-IR level; the Taylor-model operations are compiled
# once each and called (inlining them at every call site multiplies the compile time).

_down = _inline(rnd.down1)
_up = _inline(rnd.up1)

CONST_NAMES = ("u", "u_mulc", "gamma_mul", "pairs_eta", "terms_eta", "sum_lin", "sum_quad", "floor", "gamma_dot", "dot_eta", "sum_cube")
"""Entries of ``consts``: unit roundoff; ``>= u`` for products with a float; ``gamma_M``
of a product; ``K eta``; ``P eta``; ``sum_factor(n)``; ``sum_factor(n (n + 1) / 2)``;
the floor of upper bounds; ``gamma_d`` and ``P d eta`` of a float matrix product;
``sum_factor`` of the number of cubic monomials."""
U, U_MULC, G_MUL, PAIRS_ETA, TERMS_ETA, F_LIN, F_QUAD, FLOOR, G_DOT, DOT_ETA, F_CUBE = range(11)
NORM = 4
"""Index of ``norm`` in a slot's summary ``S[t]``: rows 0 to 3 hold the degree sums D_0 to D_3."""


GROUP_MIN = 16
"""Boxes per pass from which an order-3 product sums each coefficient's pairs in one loop
over the boxes (with fewer boxes, as a small batch's last block, one loop per pair costs
less: a dense product in 5 variables 480 against 600 ns per box on 8 boxes, the same on
12 to 16, 210 against 255 on 20 and 190 against 245 on 31)."""


@_inline
def _ub(x, floor):
    """``up1(x)`` raised to the floor."""
    r = _up(x)
    return r if r > floor else floor


@_inline
def _mag(lo, hi):
    a = abs(lo)
    b = abs(hi)
    return a if a >= b else b


@_op
def _summary(C, S, t, m, n, order, k):
    """Upper bounds of ``D_0 .. D_3`` (``D_d = 0`` above the order) and ``norm`` of slot ``t`` into ``S[t]``."""
    P = C.shape[1]
    nq = n * (n + 1) // 2
    top2 = n + 1 + nq if order >= 3 else P
    for r in range(m):
        S[t, 0, r] = abs(C[t, 0, r])
        S[t, 1, r] = 0.0
        S[t, 2, r] = 0.0
        S[t, 3, r] = 0.0
    for v in range(1, n + 1):
        for r in range(m):
            S[t, 1, r] += abs(C[t, v, r])
    for v in range(n + 1, top2):
        for r in range(m):
            S[t, 2, r] += abs(C[t, v, r])
    for v in range(top2, P):
        for r in range(m):
            S[t, 3, r] += abs(C[t, v, r])
    _scale_summary(S, t, m, order, k)


@_inline
def _degree_of(v, n, top2):
    """The summary row (1, 2 or 3) of coefficient ``v >= 1``: its degree."""
    return 1 if v <= n else (2 if v < top2 else 3)


@_op
def _scale_summary(S, t, m, order, k):
    """``S[t]`` from the plain sums ``sum |c_v|`` per degree in rows 1 to 3 (and ``|c_0|``
    in row 0): their upper bounds and ``norm`` (the last step of :func:`_summary`)."""
    fl = k[FLOOR]
    f1 = k[F_LIN]
    f2 = k[F_QUAD]
    f3 = k[F_CUBE]
    # One loop per order: a test of the order inside the loop over the boxes keeps LLVM
    # from vectorizing it (order 2: 7.8 against 2.4 ns per box); the same operations.
    if order >= 3:
        for r in range(m):
            d1 = _ub(S[t, 1, r] * f1, fl)
            d2 = _ub(S[t, 2, r] * f2, fl)
            d3 = _ub(S[t, 3, r] * f3, fl)
            S[t, 1, r] = d1
            S[t, 2, r] = d2
            S[t, 3, r] = d3
            S[t, NORM, r] = _ub(_up(_up(S[t, 0, r] + d1) + d2) + d3, fl)
    elif order == 2:  # the norm as before order 3 existed, bit for bit
        for r in range(m):
            d1 = _ub(S[t, 1, r] * f1, fl)
            d2 = _ub(S[t, 2, r] * f2, fl)
            S[t, 1, r] = d1
            S[t, 2, r] = d2
            S[t, 3, r] = 0.0
            S[t, NORM, r] = _ub(_up(S[t, 0, r] + d1) + d2, fl)
    else:
        for r in range(m):
            d1 = _ub(S[t, 1, r] * f1, fl)
            S[t, 1, r] = d1
            S[t, 2, r] = 0.0
            S[t, 3, r] = 0.0
            S[t, NORM, r] = _ub(_up(S[t, 0, r] + d1) + 0.0, fl)


@_inline
def _open_summary(S, t, r, c0):
    """Start box ``r``'s summary of slot ``t`` from its constant coefficient ``c0``: the
    degree sums that the caller adds up as it makes the other coefficients start at 0."""
    S[t, 0, r] = abs(c0)
    S[t, 1, r] = 0.0
    S[t, 2, r] = 0.0
    S[t, 3, r] = 0.0


@_inline
def _mulc_remainder(RL, RH, S, t, i, c, r, k):
    """Box ``r``'s remainder of slot ``t`` = slot ``i`` * ``c``, from slot ``i``'s remainder
    and summary (``sum_t |fl(a_t c) - a_t c| <= u norm |c| + P eta``); ``t`` may be ``i``."""
    _mulc_remainder_signed(RL, RH, S, t, i, c, r, k, c >= 0.0)


@_inline
def _mulc_remainder_signed(RL, RH, S, t, i, c, r, k, nonneg):
    """:func:`_mulc_remainder` with ``nonneg = c >= 0`` given (a caller's loop over the
    boxes then holds no test of ``c``)."""
    e = _ub(_up(_up(_up(S[i, NORM, r] * abs(c)) * k[U_MULC]) + k[TERMS_ETA]), k[FLOOR])
    if nonneg:
        lo = _down(RL[i, r] * c)
        hi = _up(RH[i, r] * c)
    else:
        lo = _down(RH[i, r] * c)
        hi = _up(RL[i, r] * c)
    RL[t, r] = _down(lo - e)
    RH[t, r] = _up(hi + e)


@_inline
def _pairs_set(C, t, i, j, w, m, cnt, a0, b0, a1, b1, a2, b2, a3, b3, a4, b4, a5, b5, a6, b6, a7, b7):
    """Coefficient ``w`` of slot ``t`` = the sum of its ``cnt`` (1 to 8) pair products
    ``C[i, a] C[j, b]`` in their order, from ``+0``, in one pass over the boxes: the same
    operations in the same order as zeroing the coefficient and adding the pairs four at a
    time, as before (the same bits: a partial sum is a double either way). An order-3
    coefficient has at most 8 pairs. (Adding its magnitude to the degree sum in the same
    pass measured slower: a dense product 114 -> 130 ns per box.)"""
    if cnt == 1:
        for r in range(m):
            z = 0.0 + C[i, a0, r] * C[j, b0, r]
            C[t, w, r] = z
    elif cnt == 2:
        for r in range(m):
            z = (0.0 + C[i, a0, r] * C[j, b0, r]) + C[i, a1, r] * C[j, b1, r]
            C[t, w, r] = z
    elif cnt == 3:
        for r in range(m):
            z = ((0.0 + C[i, a0, r] * C[j, b0, r]) + C[i, a1, r] * C[j, b1, r]) + C[i, a2, r] * C[j, b2, r]
            C[t, w, r] = z
    elif cnt == 4:
        for r in range(m):
            z = (((0.0 + C[i, a0, r] * C[j, b0, r]) + C[i, a1, r] * C[j, b1, r]) + C[i, a2, r] * C[j, b2, r]) + C[i, a3, r] * C[j, b3, r]
            C[t, w, r] = z
    elif cnt == 5:
        for r in range(m):
            z = ((((0.0 + C[i, a0, r] * C[j, b0, r]) + C[i, a1, r] * C[j, b1, r]) + C[i, a2, r] * C[j, b2, r]) + C[i, a3, r] * C[j, b3, r]) + C[i, a4, r] * C[j, b4, r]
            C[t, w, r] = z
    elif cnt == 6:
        for r in range(m):
            z = (((((0.0 + C[i, a0, r] * C[j, b0, r]) + C[i, a1, r] * C[j, b1, r]) + C[i, a2, r] * C[j, b2, r]) + C[i, a3, r] * C[j, b3, r]) + C[i, a4, r] * C[j, b4, r]) + C[i, a5, r] * C[j, b5, r]
            C[t, w, r] = z
    elif cnt == 7:
        for r in range(m):
            z = ((((((0.0 + C[i, a0, r] * C[j, b0, r]) + C[i, a1, r] * C[j, b1, r]) + C[i, a2, r] * C[j, b2, r]) + C[i, a3, r] * C[j, b3, r]) + C[i, a4, r] * C[j, b4, r]) + C[i, a5, r] * C[j, b5, r]) + C[i, a6, r] * C[j, b6, r]
            C[t, w, r] = z
    else:
        for r in range(m):
            z = (((((((0.0 + C[i, a0, r] * C[j, b0, r]) + C[i, a1, r] * C[j, b1, r]) + C[i, a2, r] * C[j, b2, r]) + C[i, a3, r] * C[j, b3, r]) + C[i, a4, r] * C[j, b4, r]) + C[i, a5, r] * C[j, b5, r]) + C[i, a6, r] * C[j, b6, r]) + C[i, a7, r] * C[j, b7, r]
            C[t, w, r] = z


@_op
def _mul(C, RL, RH, S, t, i, j, m, n, order, qi, qj, pt, k, mono, mi, mj):
    """Slot ``t`` = slot ``i`` * slot ``j`` (``t`` differs from both).

    ``mono`` (P,): the variables of each monomial as bits (empty: every pair, as ``mi`` or
    ``mj`` -1); ``mi``, ``mj``: bits of the variables slot ``i`` / ``j`` may depend on. At order 3 the pairs with a
    monomial outside a factor's variables are skipped: their coefficient there is an exact
    zero, so the product is a signed zero and the sum the same bits (it starts at +0 and
    never becomes -0: ``x + (+-0) = x``, ``+0 + (-0) = +0``).

    Each coefficient is the sum of its pairs' products in the pair table's order, from
    ``+0``; at order 3 up to four pairs of one coefficient per pass over the boxes. ``pt``
    may also be a product's own list of the pairs that are not exactly zero (in the full
    table's order, ``tm_tape.product_pairs``, with ``mono`` empty): a target without a
    pair there is an exact ``+0``, which the degree sums skip (the same bits). The
    degree sums of the summary are added up as each coefficient is made, in
    :func:`_summary`'s order (the same bits)."""
    P = C.shape[1]
    for r in range(m):
        c0 = C[i, 0, r] * C[j, 0, r]
        C[t, 0, r] = c0
        _open_summary(S, t, r, c0)
    for v in range(1, n + 1):
        for r in range(m):
            cv = C[i, 0, r] * C[j, v, r] + C[i, v, r] * C[j, 0, r]
            C[t, v, r] = cv
            S[t, 1, r] += abs(cv)
    top2 = n + 1 + n * (n + 1) // 2
    skip = order >= 3 and mono.shape[0] > 0 and (mi != -1 or mj != -1)
    if order >= 3 and m < GROUP_MIN:  # every coefficient of degree 2 and 3, pair by pair (few boxes)
        for w in range(n + 1, P):
            for r in range(m):
                C[t, w, r] = 0.0
        for q in range(pt.shape[1]):
            w = pt[2, q]
            if w > n:
                ii = pt[0, q]
                jj = pt[1, q]
                if skip and ((mono[ii] & ~mi) != 0 or (mono[jj] & ~mj) != 0):
                    continue
                for r in range(m):
                    C[t, w, r] += C[i, ii, r] * C[j, jj, r]
        for w in range(n + 1, P):
            d = 2 if w < top2 else 3
            for r in range(m):
                S[t, d, r] += abs(C[t, w, r])
    elif order >= 3:  # the same, coefficient by coefficient, up to four pairs per pass over the boxes
        Q = pt.shape[1]
        q = 0
        done = n  # the targets up to here are written; a target without a pair in pt is zero
        while q < Q:
            w = pt[2, q]
            if w <= n:
                q += 1
                continue
            for z in range(done + 1, w):
                for r in range(m):
                    C[t, z, r] = 0.0
            done = w
            d = 2 if w < top2 else 3
            cnt = 0  # this target's pairs (at order 3 at most 8), gathered
            a0 = b0 = a1 = b1 = a2 = b2 = a3 = b3 = a4 = b4 = a5 = b5 = a6 = b6 = a7 = b7 = 0
            while q < Q and pt[2, q] == w:
                ii = pt[0, q]
                jj = pt[1, q]
                q += 1
                if skip and ((mono[ii] & ~mi) != 0 or (mono[jj] & ~mj) != 0):
                    continue
                if cnt == 0:
                    a0, b0 = ii, jj
                elif cnt == 1:
                    a1, b1 = ii, jj
                elif cnt == 2:
                    a2, b2 = ii, jj
                elif cnt == 3:
                    a3, b3 = ii, jj
                elif cnt == 4:
                    a4, b4 = ii, jj
                elif cnt == 5:
                    a5, b5 = ii, jj
                elif cnt == 6:
                    a6, b6 = ii, jj
                elif cnt == 7:
                    a7, b7 = ii, jj
                cnt += 1
            if cnt == 0:  # an exact +0 (its magnitude adds nothing to the degree sum)
                for r in range(m):
                    C[t, w, r] = 0.0
            else:  # order 3: at most 8 pairs (the subsets of a cubic monomial's factors)
                _pairs_set(C, t, i, j, w, m, cnt, a0, b0, a1, b1, a2, b2, a3, b3, a4, b4, a5, b5, a6, b6, a7, b7)
                for r in range(m):
                    S[t, d, r] += abs(C[t, w, r])
        for z in range(done + 1, P):
            for r in range(m):
                C[t, z, r] = 0.0
    elif order == 2:
        for q in range(qi.shape[0]):
            w = n + 1 + q
            ii = 1 + qi[q]
            jj = 1 + qj[q]
            if ii != jj:
                for r in range(m):
                    cw = C[i, 0, r] * C[j, w, r] + C[i, w, r] * C[j, 0, r] + C[i, ii, r] * C[j, jj, r] + C[i, jj, r] * C[j, ii, r]
                    C[t, w, r] = cw
                    S[t, 2, r] += abs(cw)
            else:
                for r in range(m):
                    cw = C[i, 0, r] * C[j, w, r] + C[i, w, r] * C[j, 0, r] + C[i, ii, r] * C[j, ii, r]
                    C[t, w, r] = cw
                    S[t, 2, r] += abs(cw)
    _scale_summary(S, t, m, order, k)
    fl = k[FLOOR]
    g = k[G_MUL]
    pe = k[PAIRS_ETA]
    # The truncation bound of each order in its own loop over the boxes (vectorized, as in
    # :func:`_scale_summary`); the rest of the remainder in :func:`_mul_remainder`.
    if order >= 3:  # sum over d + e > 3 of D^a_d D^b_e
        for r in range(m):
            trunc = _up(_up(_up(S[i, 1, r] * S[j, 3, r]) + _up(S[i, 2, r] * _up(S[j, 2, r] + S[j, 3, r])))
                        + _up(S[i, 3, r] * _up(_up(S[j, 1, r] + S[j, 2, r]) + S[j, 3, r])))
            _mul_remainder(RL, RH, S, t, i, j, r, trunc, g, pe, fl)
    elif order == 2:
        for r in range(m):
            trunc = _up(_up(S[i, 1, r] * S[j, 2, r]) + _up(S[i, 2, r] * _up(S[j, 2, r] + S[j, 1, r])))
            _mul_remainder(RL, RH, S, t, i, j, r, trunc, g, pe, fl)
    else:
        for r in range(m):
            trunc = _up(S[i, 1, r] * S[j, 1, r])
            _mul_remainder(RL, RH, S, t, i, j, r, trunc, g, pe, fl)


@_inline
def _mul_remainder(RL, RH, S, t, i, j, r, trunc, g, pe, fl):
    """Box ``r``'s remainder of slot ``t`` = slot ``i`` * slot ``j`` from the truncation bound
    ``trunc``: the cross terms of the polynomial parts with the remainders, and rounding."""
    ma = _mag(RL[i, r], RH[i, r])
    mb = _mag(RL[j, r], RH[j, r])
    na = S[i, NORM, r]
    nb = S[j, NORM, r]
    cross = _up(_up(na * mb) + _up(ma * _up(nb + mb)))
    rnde = _up(_up(g * _up(na * nb)) + pe)
    e = _ub(_up(trunc + cross) + rnde, fl)
    RL[t, r] = -e
    RH[t, r] = e


@_op
def _add(C, RL, RH, S, t, i, j, m, n, order, k, sign):
    """Slot ``t`` = slot ``i`` + ``sign`` slot ``j``, ``sign`` = +-1 (``t`` may be ``i``).

    The coefficients and their degree sums in one pass (the sums in :func:`_summary`'s
    order: the same bits)."""
    P = C.shape[1]
    top2 = n + 1 + n * (n + 1) // 2 if order >= 3 else P
    if sign > 0:
        for r in range(m):
            c0 = C[i, 0, r] + C[j, 0, r]
            C[t, 0, r] = c0
            _open_summary(S, t, r, c0)
    else:
        for r in range(m):
            c0 = C[i, 0, r] - C[j, 0, r]
            C[t, 0, r] = c0
            _open_summary(S, t, r, c0)
    for v in range(1, P):
        d = _degree_of(v, n, top2)
        if sign > 0:
            for r in range(m):
                cv = C[i, v, r] + C[j, v, r]
                C[t, v, r] = cv
                S[t, d, r] += abs(cv)
        else:
            for r in range(m):
                cv = C[i, v, r] - C[j, v, r]
                C[t, v, r] = cv
                S[t, d, r] += abs(cv)
    _scale_summary(S, t, m, order, k)
    fl = k[FLOOR]
    u = k[U]
    if sign > 0:  # one loop per sign (vectorized, as in _scale_summary)
        for r in range(m):
            e = _ub(u * S[t, NORM, r], fl)
            lo = _down(_down(RL[i, r] + RL[j, r]) - e)
            hi = _up(_up(RH[i, r] + RH[j, r]) + e)
            RL[t, r] = lo
            RH[t, r] = hi
    else:
        for r in range(m):
            e = _ub(u * S[t, NORM, r], fl)
            lo = _down(_down(RL[i, r] - RH[j, r]) - e)
            hi = _up(_up(RH[i, r] - RL[j, r]) + e)
            RL[t, r] = lo
            RH[t, r] = hi


@_op
def _neg(C, RL, RH, S, t, i, m):
    for v in range(C.shape[1]):
        for r in range(m):
            C[t, v, r] = -C[i, v, r]
    for r in range(m):
        lo = -RH[i, r]
        hi = -RL[i, r]
        RL[t, r] = lo
        RH[t, r] = hi
        for d in range(NORM + 1):
            S[t, d, r] = S[i, d, r]


@_op
def _addc(C, RL, RH, S, t, i, c, m, k, sign):
    """Slot ``t`` = slot ``i`` + ``c`` (``sign`` = 1) or ``c`` - slot ``i`` (``sign`` = -1);
    only the constant coefficient is rounded."""
    fl = k[FLOOR]
    u = k[U]
    for v in range(1, C.shape[1]):
        for r in range(m):
            C[t, v, r] = sign * C[i, v, r]  # exact
    if sign > 0:  # one loop per sign (vectorized, as in _scale_summary)
        for r in range(m):
            c0 = C[i, 0, r] + c
            C[t, 0, r] = c0
            e = _ub(u * abs(c0), fl)
            lo = _down(RL[i, r] - e)
            hi = _up(RH[i, r] + e)
            RL[t, r] = lo
            RH[t, r] = hi
            _addc_summary(S, t, i, r, c0, fl)
    else:
        for r in range(m):
            c0 = c - C[i, 0, r]
            C[t, 0, r] = c0
            e = _ub(u * abs(c0), fl)
            lo = _down(-RH[i, r] - e)  # both read before either is written (t may be i)
            hi = _up(-RL[i, r] + e)
            RL[t, r] = lo
            RH[t, r] = hi
            _addc_summary(S, t, i, r, c0, fl)


@_inline
def _addc_summary(S, t, i, r, c0, fl):
    """Box ``r``'s summary of slot ``t`` = slot ``i`` plus a constant, its constant
    coefficient ``c0``: slot ``i``'s degree sums and a new norm."""
    S[t, 0, r] = abs(c0)
    S[t, 1, r] = S[i, 1, r]
    S[t, 2, r] = S[i, 2, r]
    S[t, 3, r] = S[i, 3, r]
    if S[i, 3, r] != 0.0:  # a cubic part (order 3); else the sum as at order 2, bit for bit
        S[t, NORM, r] = _ub(_up(_up(abs(c0) + S[i, 1, r]) + S[i, 2, r]) + S[i, 3, r], fl)
    else:
        S[t, NORM, r] = _ub(_up(abs(c0) + S[i, 1, r]) + S[i, 2, r], fl)


@_op
def _mulc_lane(C, RL, RH, S, t, i, c, r, k):
    """One box ``r`` of slot ``t`` = slot ``i`` * ``c``: coefficients and remainder
    (``sum_t |fl(a_t c) - a_t c| <= u norm |c| + P eta``); the caller updates the summary."""
    for v in range(C.shape[1]):
        C[t, v, r] = C[i, v, r] * c
    _mulc_remainder(RL, RH, S, t, i, c, r, k)


@_op
def _mulc(C, RL, RH, S, t, i, c, m, n, order, k):
    """Slot ``t`` = slot ``i`` * the float ``c`` (the remainder first, from slot ``i``'s
    summary; then the coefficients and their degree sums in one pass, as :func:`_add`)."""
    if c >= 0.0:  # one loop per sign of c (vectorized, as in _scale_summary)
        for r in range(m):
            _mulc_remainder_signed(RL, RH, S, t, i, c, r, k, True)
    else:
        for r in range(m):
            _mulc_remainder_signed(RL, RH, S, t, i, c, r, k, False)
    P = C.shape[1]
    top2 = n + 1 + n * (n + 1) // 2 if order >= 3 else P
    for r in range(m):
        c0 = C[i, 0, r] * c
        C[t, 0, r] = c0
        _open_summary(S, t, r, c0)
    for v in range(1, P):
        d = _degree_of(v, n, top2)
        for r in range(m):
            cv = C[i, v, r] * c
            C[t, v, r] = cv
            S[t, d, r] += abs(cv)
    _scale_summary(S, t, m, order, k)


@_op
def _const(C, RL, RH, S, t, c, m, n, order, k):
    for r in range(m):
        C[t, 0, r] = c
        RL[t, r] = 0.0
        RH[t, r] = 0.0
    for v in range(1, C.shape[1]):
        for r in range(m):
            C[t, v, r] = 0.0
    _summary(C, S, t, m, n, order, k)
