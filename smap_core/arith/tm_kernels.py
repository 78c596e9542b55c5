"""Compiled (numba) Taylor-model kernels of order 1, 2 and 3 on raw arrays, one box at a time.

The ``pa``/``pj`` criteria spend their time in Taylor-model arithmetic on small objects
(a few thousand scalar models per box). These kernels run that arithmetic box by box in
one compiled loop instead of one numpy pass per operation and batch:

* :func:`run_tape`: a straight-line program over scalar Taylor models (the opcodes of
  ``smap_core.robot.interval_tape``: constants, ``+``, ``-``, ``*``, negation, sums and
  products with float constants, squares, reciprocals), fed with the models of ``cos q_k``,
  ``sin q_k``;
* :func:`precondition_eliminate`: ``X = P A Q`` with float matrices ``P``, ``Q`` and the
  Gaussian elimination without pivoting of ``X`` in Taylor-model arithmetic; per box the
  range bound of every pivot (``-inf, inf`` after the first pivot that may vanish: the
  elimination stops there, the verdict is already "not proven").

Representation (as ``smap_core.arith.taylor``): a scalar model is a row of ``P``
coefficients in the normalized variables ``x in [-1, 1]^n`` (monomials in graded order:
``1``, ``x_0 .. x_{n-1}``, then ``x_i x_j``, ``i <= j``, lexicographic) and a remainder
interval ``[rlo, rhi]``; beside it the kernels keep upper bounds of its degree sums
``D_d = sum_{deg t = d} |c_t|`` and of ``norm = sum_t |c_t|``.

Guarantee (the Taylor-model inclusion, Makino & Berz 2003): if the inputs enclose their
functions on the box, every result encloses its exact function there, floating-point
rounding included. Coefficients are computed in round-to-nearest (``fastmath=False``:
no reassociation, no FMA contraction, IEEE NaN and subnormal semantics); their rounding
errors are bounded a priori and added to the remainder:

* a sum ``c_t = fl(a_t + b_t)`` errs by at most ``u |c_t|`` (Higham eq. 2.5), in all at
  most ``u norm(c)``;
* a coefficient that sums ``m`` products errs by at most ``gamma_m sum |a_i||b_j| +
  m eta/2`` (Higham eq. 3.13 with gradual underflow): in all at most
  ``gamma_M norm(a) norm(b) + K eta`` for a product (``M`` the most pairs of one
  coefficient, ``K`` all pairs) and ``gamma_d (|P| norm(A))_ij + P d eta`` for an entry of
  a product with a float matrix of inner dimension ``d``;
* the pairs of a product beyond the order are bounded by the degree sums
  ``sum_{d + e > k} D^a_d D^b_e``, the cross terms by ``norm(a) |I_b| + |I_a| (norm(b) +
  |I_b|)`` (``|x^t| <= 1``);
* ``1 / x`` (the pivots) expands around the constant coefficient with an interval
  enclosure of ``1 / c_0`` and the Lagrange remainder ``|d|^(k+1) / min|y|^(k+2)``
  (as ``taylor_ops.reciprocal``);
* range bounds (as ``TaylorModel.bound``): the univariate parts ``a_j x_j + b_j x_j^2``
  exactly (vertex checked), the mixed monomials in ``[-|c|, |c|]``, and at order 3 every
  cubic monomial (each has an odd power) in ``[-|c|, |c|]``; on request the elimination
  also bounds over the unit ball ``|x|_2 <= 1`` inscribed in the box (``_bound_ball``:
  the linear part by its Euclidean norm), which proves a ball around the box centre.

The scalar operations (products, sums, constants, the summaries) live in
``smap_core.arith.tm_ops``; this module holds the tape, the range bounds and the
elimination. Order 1 and 2 have their own loops (the products written out); order 3 takes the
products' pairs from the space's table (``tables``) and keeps a fourth degree sum ``D_3``.
The order-1 and order-2 results are those of the kernels before order 3 existed, bit for bit.

Every bound is moved with the scalar forms of ``smap_core.arith.rounding`` (``up1``,
``down1``: the bound of a correctly rounded operation's exact result), compiled here;
this module holds no rounding formula of its own and no rounding constant: the factors
``u``, ``gamma_m``, ``m eta`` and the summation factors are computed by the caller with
``rounding`` and ``taylor_space`` and passed in ``consts`` (see :data:`CONST_NAMES`). An
upper bound below ``consts[FLOOR]`` (``taylor_space.BOUND_FLOOR``) is raised to it (a
larger bound, never subnormal). NaN (``0 * inf``) only ever reaches ``up1``/``down1``,
which map it to the trivial bound.

The results are not bit-identical to the numpy path (which evaluates some error sums in
one piece and multiplies by float matrices in one product); both are enclosures, and
``tests/arith/test_tm_kernels.py`` checks these kernels against mpmath at sample points.
"""

from __future__ import annotations

import functools

from smap_core import _kernel_cache  # noqa: F401  (before any kernel: the kernel cache's place, the CPU)
import numpy as np

from smap_core.arith.tm_ops import (  # noqa: F401  (the scalar operations and their constants, re-exported)
    CONST_NAMES, DOT_ETA, F_CUBE, F_LIN, F_QUAD, FLOOR, G_DOT, G_MUL, GROUP_MIN, NORM, PAIRS_ETA, TERMS_ETA, U, U_MULC,
    _add, _addc, _const, _down, _inline, _jit, _mag, _mul, _mulc, _mulc_lane, _neg, _op, _summary, _ub, _up,
)

__all__ = ["CONST_NAMES", "affine_sincos", "run_tape", "precondition_eliminate", "tables"]

# Opcodes (as smap_core.robot.interval_tape).
CONST, ADD, SUB, MUL, NEG, ADDC, MULC, CSUB, SQR, RECIP = range(10)

BLOCK = 64
"""Boxes per pass of the elimination: every operation runs over a block of boxes (the
innermost loops, along contiguous memory: slot arrays are ``(slot, coefficient, box)``).
Each box is computed alone: the block size never changes a result. Measured on 2,048
boxes of the whole robot (0.19 rad, spatial6's ``J*`` in the frame of body 2 at order 3,
its ``A`` at order 2): the elimination of ``J*`` 48 us per box at 16, 42 at 32 or 64;
``pa2`` 209 us at 16, 192 at 64."""
TAPE_BLOCK = 128
"""Boxes per pass of ``run_tape`` at orders 1 and 2 (half as many at order 3, where a
slot is four times as large): a program of about 1,800 operations costs a call per
operation and block, so wider blocks pay (spatial6's ``J*`` at order 2 in 5 variables:
90 us per box at 16, 78 at 32, 70 at 64, 72 at 128 with the kernels of scalar loops;
with the loops over the boxes vectorized, 32.9 at 64, 28.5 at 128, 28.1 at 256; at
order 3 66.3 at 64 and 128, 68.9 at 256). Each box is computed alone: the block size
never changes a result."""


@functools.lru_cache(maxsize=None)
@functools.lru_cache(maxsize=256)
def tables(space) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The monomial tables of ``space`` (a ``taylor_space.TMSpace``) the kernels take:
    ``qi, qj`` (the factors of the quadratic monomials) and ``pt (3, K)``, the pairs of a
    product (``mul_i``, ``mul_j``, their target), used at order 3. Made once per space
    (the spaces are cached objects): the arrays are shared, not to be written."""
    qi, qj = space.quad_i, space.quad_j
    if space.order >= 3:
        target = np.repeat(np.arange(space.size), np.diff(np.r_[space.first_pair, len(space.mul_i)]))
        pt = np.ascontiguousarray(np.stack([space.mul_i, space.mul_j, target]).astype(np.int64))
    else:
        pt = np.zeros((3, 0), dtype=np.int64)
    return np.ascontiguousarray(qi), np.ascontiguousarray(qj), pt


# Every kernel below works on one block of ``m`` boxes: ``C (slots, P, K)`` coefficients,
# ``RL``, ``RH (slots, K)`` remainder bounds, ``S (slots, 4, K)`` upper bounds of the degree
# sums D_0, D_1, D_2 and of the norm.


@_inline
def _univariate(a, b):
    """Upper bounds ``(neg, pos)`` of ``-min`` and ``max`` of ``a x + b x^2`` over ``x in
    [-1, 1]``, both at least 0: the ends exactly, the vertex where it lies inside."""
    ab = abs(b)
    vertex = 0.0
    if abs(a) <= 2.0 * ab and b != 0.0:  # the vertex -a/(2b) lies in [-1, 1]
        vertex = _up(_up(_up(a * a) / ab) * 0.25)
    neg = _up(-(a + b))
    x = _up(-(b - a))
    neg = neg if neg >= x else x
    pos = _up(a + b)
    x = _up(b - a)
    pos = pos if pos >= x else x
    if b > 0.0 and vertex > neg:
        neg = vertex
    if b < 0.0 and vertex > pos:
        pos = vertex
    neg = neg if neg > 0.0 else 0.0
    pos = pos if pos > 0.0 else 0.0
    return neg, pos


@_op
def _bound1(C, RL, RH, t, r, n, order, qi, qj, sq):
    """Range enclosure ``[lo, hi]`` of box ``r`` of slot ``t`` over ``[-1, 1]^n`` (as
    ``TaylorModel.bound``: exact univariate parts, mixed monomials in ``[-|c|, |c|]``)."""
    sneg = 0.0
    spos = 0.0
    for v in range(n):
        a = C[t, 1 + v, r]
        if order >= 2:
            neg, pos = _univariate(a, C[t, sq[v], r])
        else:
            neg = abs(a)
            pos = neg
        sneg = _up(sneg + neg)
        spos = _up(spos + pos)
    odd = 0.0
    if order >= 2:
        for q in range(qi.shape[0]):
            if qi[q] != qj[q]:
                odd = _up(odd + abs(C[t, n + 1 + q, r]))
    if order >= 3:  # every cubic monomial has an odd power: in [-|c|, |c|]
        for v in range(n + 1 + qi.shape[0], C.shape[1]):
            odd = _up(odd + abs(C[t, v, r]))
    c0 = C[t, 0, r]
    lo = _down(_down(c0 - _up(sneg + odd)) + RL[t, r])
    hi = _up(_up(c0 + _up(spos + odd)) + RH[t, r])
    return lo, hi


@_op
def _bound_ball(C, RL, RH, t, r, n, order, qi, qj, sq, bw):
    """Range enclosure ``[lo, hi]`` of box ``r`` of slot ``t`` over the unit ball
    ``|x|_2 <= 1`` (inside ``[-1, 1]^n``, so the remainder holds there): the linear part
    in ``[-|a|_2, |a|_2]`` (Cauchy-Schwarz); the squares ``sum b_v x_v^2`` in
    ``[min(0, min b), max(0, max b)]`` (weights ``x_v^2 >= 0`` of sum at most 1); the mixed
    quadratic monomials, ``x^T H x`` with ``H`` symmetric and zero-diagonal, in ``[-|H|_F,
    |H|_F]`` (``|H|_2 <= |H|_F``, ``|H|_F^2 = sum c^2 / 2``); each cubic monomial ``x^e``
    in ``[-bw, bw]``, ``bw`` an upper bound of its largest magnitude on the ball
    (``taylor_space.ball_weights``)."""
    s2 = 0.0
    for v in range(n):
        a = C[t, 1 + v, r]
        s2 = _up(s2 + _up(a * a))
    lin = _up(np.sqrt(s2))
    qlo = 0.0
    qhi = 0.0
    if order >= 2:
        bmin = 0.0
        bmax = 0.0
        for v in range(n):
            b = C[t, sq[v], r]
            bmin = b if b < bmin else bmin
            bmax = b if b > bmax else bmax
        f2 = 0.0
        for q in range(qi.shape[0]):
            if qi[q] != qj[q]:
                h = C[t, n + 1 + q, r]
                f2 = _up(f2 + _up(_up(h * h) * 0.5))
        off = _up(np.sqrt(f2))
        qlo = _down(bmin - off)
        qhi = _up(bmax + off)
    cub = 0.0
    if order >= 3:
        for v in range(n + 1 + qi.shape[0], C.shape[1]):
            cub = _up(cub + _up(abs(C[t, v, r]) * bw[v]))
    c0 = C[t, 0, r]
    lo = _down(_down(_down(c0 - lin) + _down(qlo - cub)) + RL[t, r])
    hi = _up(_up(_up(c0 + lin) + _up(qhi + cub)) + RH[t, r])
    return lo, hi


@_op
def _range(C, RL, RH, t, r, n, order, qi, qj, sq, bw):
    """The range bound the elimination uses: over ``[-1, 1]^n`` (:func:`_bound1`), and with
    ball weights (``bw`` not empty) also over the unit ball (:func:`_bound_ball`), the two
    intersected: then every result holds on the ball only (the box's bounds hold there too)."""
    lo, hi = _bound1(C, RL, RH, t, r, n, order, qi, qj, sq)
    if bw.shape[0] > 0:
        blo, bhi = _bound_ball(C, RL, RH, t, r, n, order, qi, qj, sq, bw)
        lo = blo if blo > lo else lo
        hi = bhi if bhi < hi else hi
    return lo, hi


@_op
def _range_block(C, RL, RH, t, m, n, order, qi, qj, sq, bw, out_lo, out_hi, W):
    """:func:`_range` of boxes ``0 .. m-1`` of slot ``t`` into ``out_lo``, ``out_hi (K,)``:
    :func:`_bound1`'s operations for each box in its order, the loops over the boxes
    innermost (the boxes' chains of rounded sums run side by side instead of one after
    the other: the same bits); the ball's bound per box. ``W (3, K)`` scratch."""
    for r in range(m):
        W[0, r] = 0.0
        W[1, r] = 0.0
        W[2, r] = 0.0
    for v in range(n):  # one loop per order (no test of the order inside a loop over the boxes)
        if order >= 2:
            for r in range(m):
                neg, pos = _univariate(C[t, 1 + v, r], C[t, sq[v], r])
                W[0, r] = _up(W[0, r] + neg)
                W[1, r] = _up(W[1, r] + pos)
        else:
            for r in range(m):
                neg = abs(C[t, 1 + v, r])
                W[0, r] = _up(W[0, r] + neg)
                W[1, r] = _up(W[1, r] + neg)
    if order >= 2:
        for q in range(qi.shape[0]):
            if qi[q] != qj[q]:
                for r in range(m):
                    W[2, r] = _up(W[2, r] + abs(C[t, n + 1 + q, r]))
    if order >= 3:  # every cubic monomial has an odd power: in [-|c|, |c|]
        for v in range(n + 1 + qi.shape[0], C.shape[1]):
            for r in range(m):
                W[2, r] = _up(W[2, r] + abs(C[t, v, r]))
    for r in range(m):
        c0 = C[t, 0, r]
        out_lo[r] = _down(_down(c0 - _up(W[0, r] + W[2, r])) + RL[t, r])
        out_hi[r] = _up(_up(c0 + _up(W[1, r] + W[2, r])) + RH[t, r])
    if bw.shape[0] > 0:  # the ball's bound where it is tighter
        for r in range(m):
            lo = out_lo[r]
            hi = out_hi[r]
            blo, bhi = _bound_ball(C, RL, RH, t, r, n, order, qi, qj, sq, bw)
            out_lo[r] = blo if blo > lo else lo
            out_hi[r] = bhi if bhi < hi else hi


@_jit
def affine_sincos(r, rin, dlo, dhi, dmax, invf, invf_up, gam, etas, coef, err):  # pragma: no cover - compiled
    """The arithmetic of ``taylor_ops.sincos`` on affine models ``c + r x_j`` (the box
    variables), operation for operation, so the same bits: ``r``, ``rin`` (the input's
    remainder magnitude) ``(N,)``; ``dlo, dhi (2, k + 1, N)`` bounds of the ``i``-th
    derivative of sin (row 0) and cos (row 1) at ``c``; ``dmax (2, N)`` bounds of the
    ``(k + 1)``-th on ``c +- |r|``; ``invf[i] = fl(1 / i!)``, ``invf_up[i] >= 1 / i!``,
    ``gam[i] = gamma_(i + 2)``, ``etas[i] = (i + 2) eta``. Writes ``coef (2, k + 1, N)``,
    the coefficient of ``x_j^i``, and ``err (2, N)``, the remainder's magnitude."""
    k = coef.shape[1] - 1
    N = r.shape[0]
    for e in range(N):
        re = r[e]
        bh = abs(re)
        rp = 1.0
        ub = 1.0
        ubk = 1.0  # ub of |r|^(k + 1)
        for _ in range(k + 1):
            ubk = _up(ubk * bh)
        for f in range(2):
            acc = _up(rin[e] + _up(_up(ubk * dmax[f, e]) * invf_up[k + 1]))
            rp = 1.0
            ub = 1.0
            for i in range(k + 1):
                lo = dlo[f, i, e]
                hi = dhi[f, i, e]
                mid = 0.5 * lo + 0.5 * hi
                a = _up(hi - mid)
                b = _up(mid - lo)
                rad = a if a >= b else b
                coef[f, i, e] = mid * rp * invf[i]
                term = _up(_up(_up(abs(mid) * gam[i]) + rad) * _up(ub * invf_up[i]))
                acc = _up(acc + _up(term + etas[i]))
                rp = rp * re
                ub = _up(ub * bh)
            err[f, e] = acc


@_jit
def run_tape(op, a, b, c, dst, n_slots, in_coef, in_lo, in_hi, out, out_coef, out_lo, out_hi, n, order, qi, qj, pt, k,
             mono, in_vars, plist, pstart):  # pragma: no cover - compiled
    """Replay a program on Taylor models, a block of boxes at a time.

    ``op, a, b, c, dst``: the program (opcode, operand slots, float constant, result
    slot); slots ``0 .. n_in - 1`` hold the inputs ``in_coef (B, n_in, P)``,
    ``in_lo/in_hi (B, n_in)``; ``out`` lists the output slots, copied to ``out_coef
    (B, n_out, P)``, ``out_lo/out_hi (B, n_out)``. ``mono (P,)``: the variables of each
    monomial as bits; ``in_vars (n_in,)``: bits of the variables each input's
    coefficients may be nonzero in (every other coefficient an exact zero in every box;
    ``tm_tape.input_vars``), followed through the program (a sum or product depends on
    the variables of its operands), so that a product skips the pairs that are exactly
    zero (:func:`_mul`: the same bits). Empty ``in_vars``: every pair.
    ``plist (3, L)``, ``pstart (rows + 1,)``: at order 3, each product's own pairs
    (``plist[:, pstart[row]:pstart[row + 1]]``, ``tm_tape.product_pairs``: those of degree
    2 and 3 that the variables followed through the program leave), run without
    scanning the whole table (the same bits); ``pstart`` empty: the table, scanned.
    """
    B, n_in, P = in_coef.shape
    # a smaller batch needs no wider block (its scratch slots are touched, page by page)
    K = min(TAPE_BLOCK if order <= 2 else TAPE_BLOCK // 2, max(B, 1))
    work = n_slots  # four scratch slots for reciprocals
    C = np.empty((n_slots + 4, P, K))
    RL = np.empty((n_slots + 4, K))
    RH = np.empty((n_slots + 4, K))
    S = np.empty((n_slots + 4, NORM + 1, K))
    inv_lo = np.empty(K)
    inv_hi = np.empty(K)
    R = np.empty(K)
    alive = np.empty(K, dtype=np.bool_)
    RB = np.empty((7, K))
    box = np.empty(0)  # no ball weights: reciprocals bounded over the box
    sq = np.empty(n, dtype=np.int64)  # positions of x_v^2 (order 2 and above)
    if order >= 2:
        for q in range(qi.shape[0]):
            if qi[q] == qj[q]:
                sq[qi[q]] = n + 1 + q
    V = np.full(n_slots + 4, -1, dtype=np.int64)  # per slot: bits of the variables it may depend on
    track = in_vars.shape[0] == n_in and mono.shape[0] == P
    listed = order >= 3 and pstart.shape[0] == op.shape[0] + 1
    for start in range(0, B, K):
        m = min(K, B - start)
        if track:
            for s in range(n_in):
                V[s] = in_vars[s]
        for s in range(n_in):
            for r in range(m):
                for v in range(P):
                    C[s, v, r] = in_coef[start + r, s, v]
                RL[s, r] = in_lo[start + r, s]
                RH[s, r] = in_hi[start + r, s]
            _summary(C, S, s, m, n, order, k)
        for row in range(op.shape[0]):
            o = op[row]
            t = dst[row]
            i = a[row]
            j = b[row]
            if track:  # slots are reused: follow them row by row, in every block
                if o == CONST:
                    V[t] = 0
                elif o == ADD or o == SUB or o == MUL:
                    V[t] = V[i] | V[j]  # every slot is written before it is read: never -1 here
                else:  # MULC, ADDC, CSUB, NEG, SQR, RECIP: the operand's variables
                    V[t] = V[i]
            if listed and (o == MUL or o == SQR):
                _mul(C, RL, RH, S, t, i, j if o == MUL else i, m, n, order, qi, qj, plist[:, pstart[row] : pstart[row + 1]], k,
                     mono[:0], -1, -1)
            elif o == MUL:
                _mul(C, RL, RH, S, t, i, j, m, n, order, qi, qj, pt, k, mono, V[i], V[j])
            elif o == MULC:
                _mulc(C, RL, RH, S, t, i, c[row], m, n, order, k)
            elif o == ADD:
                _add(C, RL, RH, S, t, i, j, m, n, order, k, 1.0)
            elif o == SUB:
                _add(C, RL, RH, S, t, i, j, m, n, order, k, -1.0)
            elif o == ADDC:
                _addc(C, RL, RH, S, t, i, c[row], m, k, 1.0)
            elif o == CSUB:
                _addc(C, RL, RH, S, t, i, c[row], m, k, -1.0)
            elif o == NEG:
                _neg(C, RL, RH, S, t, i, m)
            elif o == SQR:
                _mul(C, RL, RH, S, t, i, i, m, n, order, qi, qj, pt, k, mono, V[i], V[i])
            elif o == RECIP:
                for r in range(m):
                    alive[r] = True
                _reciprocal(C, RL, RH, S, t, i, work, m, n, order, qi, qj, pt, sq, k, inv_lo, inv_hi, R, alive, box, RB)
                for r in range(m):
                    if not alive[r]:  # 0 may be in the divisor: the whole line (as on_zero="entire")
                        for v in range(P):
                            C[t, v, r] = 0.0
                        RL[t, r] = -np.inf
                        RH[t, r] = np.inf
                _summary(C, S, t, m, n, order, k)
            else:  # CONST
                _const(C, RL, RH, S, t, c[row], m, n, order, k)
        for jj in range(out.shape[0]):
            s = out[jj]
            for r in range(m):
                for v in range(P):
                    out_coef[start + r, jj, v] = C[s, v, r]
                out_lo[start + r, jj] = RL[s, r]
                out_hi[start + r, jj] = RH[s, r]


@_op
def _float_matmul_entry(C, RL, RH, S, t, rows, F, frow, fcol, left, d, m, n, order, k, err, rem, fv):
    """Slot ``t`` = sum_l F[box, frow, l] slot rows[l] (``left``), else sum_l slot rows[l] F[box, l, fcol];
    remainder symmetric: ``gamma_d sum_l |f_l| norm_l + P d eta + sum_l |f_l| |I_l|``.
    ``F`` per box of the block (``(K, ., d)``, ``d`` the inner dimension here); ``err``, ``rem (K,)``
    and ``fv (4, K)`` scratch. Each coefficient sums its terms in order from ``+0``, up to
    four terms per pass over the coefficients (the same bits as one pass per term)."""
    P = C.shape[1]
    for r in range(m):
        err[r] = 0.0
        rem[r] = 0.0
    for l0 in range(0, d, 4):
        cnt = min(4, d - l0)
        s0 = rows[l0]
        s1 = rows[l0 + 1] if cnt > 1 else s0
        s2 = rows[l0 + 2] if cnt > 2 else s0
        s3 = rows[l0 + 3] if cnt > 3 else s0
        for g in range(cnt):
            s = rows[l0 + g]
            if left:  # the factors first, then the bounds (no test inside a loop over the boxes)
                for r in range(m):
                    fv[g, r] = F[r, frow, l0 + g]
            else:
                for r in range(m):
                    fv[g, r] = F[r, l0 + g, fcol]
            for r in range(m):
                af = abs(fv[g, r])
                err[r] = _up(err[r] + _up(af * S[s, NORM, r]))
                rem[r] = _up(rem[r] + _up(af * _mag(RL[s, r], RH[s, r])))
        f0 = fv[0]
        f1 = fv[1]
        f2 = fv[2]
        f3 = fv[3]
        if l0 == 0:  # the first terms, from +0
            if cnt == 1:
                for v in range(P):
                    for r in range(m):
                        C[t, v, r] = 0.0 + f0[r] * C[s0, v, r]
            elif cnt == 2:
                for v in range(P):
                    for r in range(m):
                        C[t, v, r] = (0.0 + f0[r] * C[s0, v, r]) + f1[r] * C[s1, v, r]
            elif cnt == 3:
                for v in range(P):
                    for r in range(m):
                        C[t, v, r] = ((0.0 + f0[r] * C[s0, v, r]) + f1[r] * C[s1, v, r]) + f2[r] * C[s2, v, r]
            else:
                for v in range(P):
                    for r in range(m):
                        C[t, v, r] = (((0.0 + f0[r] * C[s0, v, r]) + f1[r] * C[s1, v, r]) + f2[r] * C[s2, v, r]) + f3[r] * C[s3, v, r]
        elif cnt == 1:
            for v in range(P):
                for r in range(m):
                    C[t, v, r] = C[t, v, r] + f0[r] * C[s0, v, r]
        elif cnt == 2:
            for v in range(P):
                for r in range(m):
                    C[t, v, r] = (C[t, v, r] + f0[r] * C[s0, v, r]) + f1[r] * C[s1, v, r]
        elif cnt == 3:
            for v in range(P):
                for r in range(m):
                    C[t, v, r] = ((C[t, v, r] + f0[r] * C[s0, v, r]) + f1[r] * C[s1, v, r]) + f2[r] * C[s2, v, r]
        else:
            for v in range(P):
                for r in range(m):
                    C[t, v, r] = (((C[t, v, r] + f0[r] * C[s0, v, r]) + f1[r] * C[s1, v, r]) + f2[r] * C[s2, v, r]) + f3[r] * C[s3, v, r]
    if d == 0:
        for v in range(P):
            for r in range(m):
                C[t, v, r] = 0.0
    g = k[G_DOT]
    de = k[DOT_ETA]
    fl = k[FLOOR]
    for r in range(m):
        e = _ub(_up(_up(g * err[r]) + de) + rem[r], fl)
        RL[t, r] = -e
        RH[t, r] = e
    _summary(C, S, t, m, n, order, k)


@_op
def _mul_interval_lane(C, RL, RH, S, t, i, ilo, ihi, r, k):
    """Box ``r``: slot ``t`` = slot ``i`` * ``[ilo, ihi]`` (finite), ``i m + (p_i + I_i) [dlo, dhi]``
    with ``m`` the midpoint (as ``TaylorModel * Interval``); the caller updates the summary."""
    mid = 0.5 * ilo + 0.5 * ihi  # as Interval.mid
    mid = mid if mid >= ilo else ilo
    mid = mid if mid <= ihi else ihi
    dm = _mag(_down(ilo - mid), _up(ihi - mid))
    extra = _up(_up(S[i, NORM, r] + _mag(RL[i, r], RH[i, r])) * dm)
    _mulc_lane(C, RL, RH, S, t, i, mid, r, k)
    RL[t, r] = _down(RL[t, r] - extra)
    RH[t, r] = _up(RH[t, r] + extra)


@_op
def _reciprocal(C, RL, RH, S, t, i, w, m, n, order, qi, qj, pt, sq, k, inv_lo, inv_hi, R, alive, bw, RB):
    """Slot ``t`` = 1 / slot ``i`` (as ``taylor_ops.reciprocal``), boxes with ``alive[r]``;
    scratch slots ``w .. w+3``, scratch ``inv_lo``, ``inv_hi``, ``R (K,)``, ``RB (7, K)``. A box where the
    hull of the range and the constant coefficient contains 0 gets ``alive[r] = False``."""
    d = w
    nw = w + 1
    g = w + 2
    p = w + 3
    P = C.shape[1]
    for v in range(P):
        for r in range(m):
            C[d, v, r] = C[i, v, r]
    for r in range(m):
        C[d, 0, r] = 0.0  # d = x - c0 exactly (the remainder stays)
        RL[d, r] = RL[i, r]
        RH[d, r] = RH[i, r]
    _summary(C, S, d, m, n, order, k)
    _range_block(C, RL, RH, i, m, n, order, qi, qj, sq, bw, RB[0], RB[1], RB[4:])
    _range_block(C, RL, RH, d, m, n, order, qi, qj, sq, bw, RB[2], RB[3], RB[4:])
    for r in range(m):
        blo = RB[0, r]
        bhi = RB[1, r]
        c0 = C[i, 0, r]
        ylo = blo if blo <= c0 else c0
        yhi = bhi if bhi >= c0 else c0
        if not (ylo > 0.0 or yhi < 0.0):
            alive[r] = False
        if not alive[r]:
            c0 = 1.0
            ylo = 1.0
            yhi = 1.0
        ilo = _down(1.0 / c0)
        ihi = _up(1.0 / c0)
        inv_lo[r] = ilo
        inv_hi[r] = ihi
        dmag = _mag(RB[2, r], RB[3, r])
        mig = ylo if ylo > 0.0 else -yhi
        num = dmag
        den = mig
        for _ in range(order):
            num = _up(num * dmag)
            den = _down(den * mig)
        den = _down(den * mig)
        den = den if den > 0.0 else 0.0
        R[r] = _up(num / den)  # den = 0 (underflow) gives inf
        _mul_interval_lane(C, RL, RH, S, g, d, ilo, ihi, r, k)
    _summary(C, S, g, m, n, order, k)
    _neg(C, RL, RH, S, nw, g, m)  # nw = -d / c0
    _addc(C, RL, RH, S, g, nw, 1.0, m, k, 1.0)  # g = 1 + nw
    if order >= 2:
        _mul(C, RL, RH, S, p, nw, nw, m, n, order, qi, qj, pt, k, pt[0, :0], -1, -1)
        _add(C, RL, RH, S, g, g, p, m, n, order, k, 1.0)  # g = 1 + nw + nw^2
    if order >= 3:
        _mul(C, RL, RH, S, d, p, nw, m, n, order, qi, qj, pt, k, pt[0, :0], -1, -1)  # d is free: nw^3
        _add(C, RL, RH, S, g, g, d, m, n, order, k, 1.0)
    for r in range(m):
        _mul_interval_lane(C, RL, RH, S, t, g, inv_lo[r], inv_hi[r], r, k)
        RL[t, r] = _down(RL[t, r] - R[r])
        RH[t, r] = _up(RH[t, r] + R[r])
    _summary(C, S, t, m, n, order, k)


@_jit
def precondition_eliminate(A_coef, A_lo, A_hi, Pm, Qm, n, order, qi, qj, pt, sq, k, piv_lo, piv_hi, bw):  # pragma: no cover - compiled
    """``X = Pm A Qm`` and Gaussian elimination without pivoting on ``X``, per box.

    ``A_coef (B, d, e, P)``, ``A_lo/A_hi (B, d, e)``: Taylor models of ``A`` (square,
    ``e == d``, or wide, ``e > d``: a redundant arm's ``J*``); ``Pm (B, d, d)``, ``Qm
    (B, e, d)`` float, so ``X`` is ``d x d``. Writes the range bound of pivot ``r`` to
    ``piv_lo/piv_hi (B, d)`` (as the numpy path: ``pivot = X[0, 0]``, ``factor = X[1:, 0]
    / pivot``, ``X = X[1:, 1:] - factor X[0, 1:]``); after the first pivot whose bound
    contains 0 the remaining ones are ``[-inf, inf]`` (a block stops once all its boxes
    failed). ``k[G_DOT]``, ``k[DOT_ETA]`` must be those of inner dimension ``max(d, e)``
    (they bound both products, ``Pm A`` of inner dimension ``d`` and ``Y Qm`` of ``e``).
    ``bw``: empty, the pivots are bounded over the box ``[-1, 1]^n``; or
    ``taylor_space.ball_weights`` of the space, the pivots and the divisors are bounded over the
    unit ball ``|x|_2 <= 1`` too (:func:`_range`): the bounds then hold on that ball.
    """
    B, d, e, P = A_coef.shape
    K = min(BLOCK, max(B, 1))  # as run_tape: a small batch needs no wider block
    base_a = 0  # A (d x e), then X = Y Qm (d x d) in the first of the same slots
    base_y = d * e
    tmp = 2 * d * e
    n_slots = tmp + 8
    C = np.empty((n_slots, P, K))
    RL = np.empty((n_slots, K))
    RH = np.empty((n_slots, K))
    S = np.empty((n_slots, NORM + 1, K))
    rows = np.empty(e, dtype=np.int64)
    err = np.empty(K)
    rem = np.empty(K)
    fv = np.empty((4, K))
    inv_lo = np.empty(K)
    inv_hi = np.empty(K)
    R = np.empty(K)
    alive = np.empty(K, dtype=np.bool_)
    RB = np.empty((7, K))
    Pb = np.empty((K, d, d))
    Qb = np.empty((K, e, d))
    recip = tmp
    fac = tmp + 1
    prod = tmp + 2
    work = tmp + 3
    for start in range(0, B, K):
        m = min(K, B - start)
        for r in range(m):
            alive[r] = True
            for p in range(d):
                piv_lo[start + r, p] = -np.inf
                piv_hi[start + r, p] = np.inf
                for q in range(d):
                    Pb[r, p, q] = Pm[start + r, p, q]
            for p in range(e):
                for q in range(d):
                    Qb[r, p, q] = Qm[start + r, p, q]
        for i in range(d):
            for j in range(e):
                s = base_a + i * e + j
                for r in range(m):
                    for v in range(P):
                        C[s, v, r] = A_coef[start + r, i, j, v]
                    RL[s, r] = A_lo[start + r, i, j]
                    RH[s, r] = A_hi[start + r, i, j]
                _summary(C, S, s, m, n, order, k)
        for i in range(d):  # Y = Pm @ A (d x e)
            for j in range(e):
                for l in range(d):
                    rows[l] = base_a + l * e + j
                _float_matmul_entry(C, RL, RH, S, base_y + i * e + j, rows, Pb, i, 0, True, d, m, n, order, k, err, rem, fv)
        for i in range(d):  # X = Y @ Qm (d x d), into A's first slots (A is no longer read)
            for l in range(e):
                rows[l] = base_y + i * e + l
            for j in range(d):
                _float_matmul_entry(C, RL, RH, S, base_a + i * d + j, rows, Qb, 0, j, False, e, m, n, order, k, err, rem, fv)
        for p in range(d):
            pv = base_a + p * d + p
            n_alive = 0
            _range_block(C, RL, RH, pv, m, n, order, qi, qj, sq, bw, RB[0], RB[1], RB[4:])
            for r in range(m):
                if alive[r]:
                    lo = RB[0, r]
                    hi = RB[1, r]
                    piv_lo[start + r, p] = lo
                    piv_hi[start + r, p] = hi
                    if not (lo > 0.0 or hi < 0.0):
                        alive[r] = False
                    else:
                        n_alive += 1
            if n_alive == 0 or p == d - 1:
                break
            _reciprocal(C, RL, RH, S, recip, pv, work, m, n, order, qi, qj, pt, sq, k, inv_lo, inv_hi, R, alive, bw, RB)
            for i in range(p + 1, d):
                _mul(C, RL, RH, S, fac, base_a + i * d + p, recip, m, n, order, qi, qj, pt, k, pt[0, :0], -1, -1)
                for j in range(p + 1, d):
                    _mul(C, RL, RH, S, prod, fac, base_a + p * d + j, m, n, order, qi, qj, pt, k, pt[0, :0], -1, -1)
                    x = base_a + i * d + j
                    _add(C, RL, RH, S, x, x, prod, m, n, order, k, -1.0)
