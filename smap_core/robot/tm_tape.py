"""The generic robot code, recorded once and replayed on Taylor models by a compiled loop.

``dynamics.a_matrix`` on ``TaylorModel`` arrays runs a few hundred vectorized numpy
operations per batch of boxes, each with its own passes over the coefficients and its
own Python overhead. As ``smap_core.robot.interval_tape`` does for intervals, the same
generic function is traced once per model (``interval_tape.record``: every scalar
``+ - *`` and negation of the generic code, on symbolic scalars) into a straight-line
program, and ``smap_core.arith.tm_kernels.run_tape`` replays it box by box on scalar
Taylor models of order 1 to 3, with the rounding rules of that module. The program is
the generic code's own sequence of operations, not a second copy of the robot.

Before the replay the program is simplified by exact real identities only (``x * 0 = 0``,
``x * 1 = x``, ``x + 0 = x``, ``0 - x = -x``, products with a constant slot become
products with a float): each rewritten operation encloses the same real function, so the
enclosure property is untouched (a Taylor model encloses a finite real function even
where its remainder is infinite). Then the slots are reused once their last reader has
run (the program holds a few hundred live values, not thousands).

``1 / x`` (``algebra.reciprocal``, recorded as ``interval_tape.RECIP``) replays as the
Taylor-model reciprocal of ``tm_kernels`` (the whole line where 0 may be in the divisor).

Inputs: the Taylor models of ``cos q_k`` and ``sin q_k`` (``taylor_ops.sincos`` of
``taylor.variables``, vectorized numpy), as the slots ``0 .. 2n - 1`` of the trace.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np

from smap_core.arith import rounding as rnd
from smap_core.arith.algebra import distinct_rows
from smap_core.arith import tm_kernels as tk
from smap_core.arith.taylor import TMSpace, variables
from smap_core.arith.taylor import _U1
from smap_core.arith.interval import Interval
from smap_core.arith.taylor_ops import _FACT, _deriv, _derivative_mag, _inv_fact_up, sincos
from smap_core.arith.taylor_space import BOUND_FLOOR, sum_factor
from smap_core.robot import interval_tape

Array = np.ndarray
CONST, ADD, SUB, MUL, NEG, ADDC, MULC, CSUB, SQR = range(9)


class TMProgram:
    """A recorded program, simplified and with reused slots, ready for ``tm_kernels.run_tape``."""

    def __init__(self, prog: interval_tape.Program):
        n_in = 2 * prog.n
        rows = _simplify(prog, n_in)
        outs = [int(s) for s in rows[1]]
        ops = rows[0]
        # Dead-code elimination from the outputs.
        need = set(outs)
        kept = []
        for r in range(len(ops) - 1, -1, -1):
            o, a, b, c, t = ops[r]
            if t in need:
                kept.append(ops[r])
                need.update(x for x in (a, b) if x >= 0)
        kept.reverse()
        # Slot reuse: a slot is free after its last reader (outputs live to the end).
        last: dict[int, int] = {}
        for r, (o, a, b, c, t) in enumerate(kept):
            for x in (a, b):
                if x >= 0:
                    last[x] = r
        for s in outs:
            last[s] = len(kept)
        where = {s: s for s in range(n_in)}  # recorded slot -> physical slot
        free: list[int] = [s for s in range(n_in) if s not in last]
        top = n_in
        out_rows = []
        for r, (o, a, b, c, t) in enumerate(kept):
            pa = where[a] if a >= 0 else -1
            pb = where[b] if b >= 0 else -1
            if free:
                dst = free.pop()
            else:
                dst, top = top, top + 1
            where[t] = dst
            out_rows.append((o, pa, pb, c, dst))
            for x in {a, b}:
                if x >= 0 and last.get(x) == r:
                    free.append(where[x])
            if last.get(t, -1) < r:  # never read (not reached after DCE, kept for safety)
                free.append(dst)
        self.n = prog.n
        self.n_slots = top
        self.op = np.array([r[0] for r in out_rows], dtype=np.int64)
        self.a = np.array([r[1] for r in out_rows], dtype=np.int64)
        self.b = np.array([r[2] for r in out_rows], dtype=np.int64)
        self.c = np.array([r[3] for r in out_rows], dtype=np.float64)
        self.dst = np.array([r[4] for r in out_rows], dtype=np.int64)
        self.out = np.array([where[s] for s in outs], dtype=np.int64)
        self.shapes = prog.shapes
        self._pairs: dict[tuple, tuple[Array, Array]] = {}

    def __len__(self) -> int:
        return len(self.op)

    def evaluate(self, space: TMSpace, cos_sin: tuple[Array, Array, Array]) -> dict[str, tuple[Array, Array, Array]]:
        """Run on input models ``(coef (B, 2n, P), lo (B, 2n), hi (B, 2n))``: per output name
        ``(coef (B, *shape, P), lo (B, *shape), hi (B, *shape))``."""
        coef, lo, hi = cos_sin
        B, _, P = coef.shape
        m = len(self.out)
        oc, ol, oh = np.empty((B, m, P)), np.empty((B, m)), np.empty((B, m))
        sp = space
        in_vars = input_vars(sp, coef)
        plist, pstart = self.product_pairs(sp, in_vars) if sp.order >= 3 else (_NO_PAIRS, _NO_START)
        tk.run_tape(self.op, self.a, self.b, self.c, self.dst, self.n_slots, coef, lo, hi, self.out, oc, ol, oh,
                    sp.nvars, sp.order, *tk.tables(sp), kernel_constants(sp, 1), monomial_vars(sp), in_vars, plist, pstart)
        result, start = {}, 0
        for name, shape in self.shapes.items():
            size = int(np.prod(shape))
            part = slice(start, start + size)
            result[name] = (oc[:, part].reshape((B, *shape, P)), ol[:, part].reshape((B, *shape)), oh[:, part].reshape((B, *shape)))
            start += size
        return result

    def product_pairs(self, space: TMSpace, in_vars: Array) -> tuple[Array, Array]:
        """Each product's pairs that are not exactly zero, for ``tm_kernels.run_tape`` at
        order 3: ``(plist (3, L), pstart (rows + 1,))``, row ``r``'s pairs
        ``plist[:, pstart[r]:pstart[r + 1]]`` (factor ``i``, factor ``j``, target), of the
        targets of degree 2 and 3, in the order of the space's pair table.

        The variables each slot may depend on are followed through the program from
        ``in_vars`` as the kernel follows them (a constant: none; a sum or a product: the
        union of its operands'; any other operation: its operand's); a pair is kept where
        each factor's monomial lies in its operand's variables (the kernel's rule for
        skipping a pair: the same pairs, in the same order). Made once per space and
        ``in_vars`` (a search has one pattern), kept on the program."""
        key = (space.nvars, space.order, in_vars.tobytes())
        hit = self._pairs.get(key)
        if hit is not None:
            return hit
        mono = monomial_vars(space)
        qi, qj, pt = tk.tables(space)
        high = pt[2] > space.nvars
        fi, fj = mono[pt[0]], mono[pt[1]]
        V = np.full(self.n_slots + 4, -1, dtype=np.int64)
        V[: len(in_vars)] = in_vars
        parts, start = [], [0]
        for o, i, j, t in zip(self.op.tolist(), self.a.tolist(), self.b.tolist(), self.dst.tolist()):
            if o == CONST:
                vt = 0
            elif o in (ADD, SUB, MUL):
                vt = int(V[i] | V[j])
            else:
                vt = int(V[i])
            if o in (MUL, SQR):
                mi, mj = int(V[i]), int(V[j] if o == MUL else V[i])
                keep = high & ((fi & ~mi) == 0) & ((fj & ~mj) == 0)
                parts.append(pt[:, keep])
                start.append(start[-1] + int(keep.sum()))
            else:
                start.append(start[-1])
            V[t] = vt
        plist = np.ascontiguousarray(np.concatenate(parts, axis=1) if parts else np.zeros((3, 0), dtype=np.int64))
        if len(self._pairs) >= 64:  # on-demand proofs meet a few patterns (held coordinates)
            self._pairs.clear()
        hit = self._pairs[key] = (plist, np.array(start, dtype=np.int64))
        return hit


_NO_PAIRS = np.zeros((3, 0), dtype=np.int64)
_NO_START = np.zeros(0, dtype=np.int64)
"""``run_tape``'s pair lists below order 3: none (the products there are written out)."""


@functools.lru_cache(maxsize=None)
def monomial_vars(space: TMSpace) -> Array:
    """The variables of each monomial of ``space`` as bits (bit ``j``: ``x_j`` appears). Shape: (P,) int64."""
    return np.ascontiguousarray((space.exponents > 0).astype(np.int64) @ (np.int64(1) << np.arange(space.nvars, dtype=np.int64)))


def input_vars(space: TMSpace, coef: Array) -> Array:
    """Per input model of ``coef (B, n_in, P)``: the bits (``monomial_vars``) of the
    variables of its coefficients that are not exactly zero in some box (a NaN counts as
    nonzero): every coefficient outside them is an exact zero in every box, which
    ``tm_kernels.run_tape`` follows through the program to skip products of zeros (the
    input ``cos q_k``, ``sin q_k`` depends on one variable, or none for a held joint).
    Shape: (n_in,) int64."""
    nz = np.any(coef != 0.0, axis=0)  # (n_in, P)
    return np.ascontiguousarray(np.bitwise_or.reduce(np.where(nz, monomial_vars(space)[None, :], 0), axis=1).astype(np.int64))


def _simplify(prog: interval_tape.Program, n_in: int) -> tuple[list[tuple[int, int, int, float, int]], Array]:
    """Rows ``(op, a, b, c, dst)`` in recorded slots, rewritten by exact identities."""
    alias: dict[int, int] = {}
    const: dict[int, float] = {}
    rows = []

    def is_const(s: int, v: float | None = None) -> bool:
        return s in const and (v is None or const[s] == v)

    for k in range(len(prog.op)):
        o, a, b, c = int(prog.op[k]), int(prog.a[k]), int(prog.b[k]), float(prog.c[k])
        t = n_in + k
        a = alias.get(a, a) if a >= 0 else a
        b = alias.get(b, b) if b >= 0 else b
        if o == CONST:
            const[t] = c
        elif o == MULC:
            if c == 0.0:
                o, a, c = CONST, -1, 0.0
                const[t] = 0.0
            elif c == 1.0:
                alias[t] = a
                continue
            elif c == -1.0:
                o = NEG
        elif o == ADDC and c == 0.0:
            alias[t] = a
            continue
        elif o == ADD:
            if is_const(a, 0.0):
                alias[t] = b
                continue
            if is_const(b, 0.0):
                alias[t] = a
                continue
        elif o == SUB:
            if is_const(b, 0.0):
                alias[t] = a
                continue
            if is_const(a, 0.0):
                o, a, b = NEG, b, -1
        elif o == MUL:
            if is_const(a, 0.0) or is_const(b, 0.0):
                o, a, b, c = CONST, -1, -1, 0.0
                const[t] = 0.0
            elif is_const(a):
                o, a, b, c = MULC, b, -1, const[a]
            elif is_const(b):
                o, b, c = MULC, -1, const[b]
            if o == MULC and c == 1.0:
                alias[t] = a
                continue
        elif o == NEG and is_const(a):
            o, a, c = CONST, -1, -const[a]  # exact
            const[t] = c
        rows.append((o, a, b, c, t))
    outs = np.array([alias.get(int(s), int(s)) for s in prog.out], dtype=np.int64)
    return _common_subexpressions(rows, outs)


def _common_subexpressions(rows: list[tuple[int, int, int, float, int]], outs: Array) -> tuple[list[tuple[int, int, int, float, int]], Array]:
    """Rows that repeat an earlier row (the same operation on the same operand slots, in
    the same order, with the same constant) read the earlier result instead: each kernel
    operation is a function of its operands alone, so the result is the same bits (the
    generic code recomputes a few dozen values, ``kin.p_ee - p`` and the like)."""
    alias: dict[int, int] = {}
    seen: dict[tuple[int, int, int, str], int] = {}
    kept = []
    for o, a, b, c, t in rows:
        a = alias.get(a, a)
        b = alias.get(b, b)
        key = (o, a, b, float(c).hex())  # the constant's bits: -0.0 is not 0.0
        if key in seen:
            alias[t] = seen[key]
            continue
        seen[key] = t
        kept.append((o, a, b, c, t))
    return kept, np.array([alias.get(int(s), int(s)) for s in outs], dtype=np.int64)


@functools.lru_cache(maxsize=256)
def kernel_constants(space: TMSpace, d: int) -> Array:
    """The factors ``tm_kernels`` needs (``tm_kernels.CONST_NAMES``), from ``rounding`` and
    ``taylor_space``; ``d`` is the inner dimension of float matrix products. Made once per
    space and ``d`` (shared: not to be written)."""
    n, P = space.nvars, space.size
    k = np.empty(len(tk.CONST_NAMES))
    k[tk.U] = rnd.U
    k[tk.U_MULC] = _U1
    k[tk.G_MUL] = rnd.gamma(space.mul_terms)
    k[tk.PAIRS_ETA] = float(rnd.up(len(space.mul_i) * rnd.ETA))
    k[tk.TERMS_ETA] = float(rnd.up(P * rnd.ETA))
    k[tk.F_LIN] = sum_factor(max(n, 1))
    k[tk.F_QUAD] = sum_factor(max(n * (n + 1) // 2, 1))
    k[tk.F_CUBE] = sum_factor(max(n * (n + 1) * (n + 2) // 6, 1))
    k[tk.FLOOR] = BOUND_FLOOR
    k[tk.G_DOT] = rnd.gamma(d)
    k[tk.DOT_ETA] = float(rnd.up(P * d * rnd.ETA))
    return k


_PROGRAMS: dict[tuple[int, str], tuple[Any, TMProgram]] = {}
"""``(id(model), name) -> (model, program)``; the model is kept so its id stays its own."""


def program(model: Any, name: str, fn: Callable[[Any], Any]) -> TMProgram:
    """The simplified recording of ``fn(q)`` (a dict of arrays) for ``model``, cached by ``name``."""
    key = (id(model), name)
    entry = _PROGRAMS.get(key)
    if entry is None:
        entry = _PROGRAMS[key] = (model, TMProgram(interval_tape.record(fn, model.n)))
    return entry[1]


def a_matrix_program(model: Any) -> TMProgram:
    """The program of ``dynamics.a_matrix(model, q)`` (output ``"A"``)."""
    from smap_core.robot import dynamics

    return program(model, "a_matrix", lambda q: {"A": dynamics.a_matrix(model, q)})


def generalized_jacobian_program(model: Any, root: int = 0) -> TMProgram:
    """The program of ``dynamics.generalized_jacobian(model, q, root=root)`` (output ``"J"``;
    its one reciprocal, of ``det`` in ``inverse3``, runs as the kernel's Taylor-model reciprocal)."""
    from smap_core.robot import dynamics

    name = "generalized_jacobian" if root == 0 else f"generalized_jacobian@{root}"
    return program(model, name, lambda q: {"J": dynamics.generalized_jacobian(model, q, root=root)})


def generalized_jacobian(model: Any, space: TMSpace, lo: Array, hi: Array, axes: list[int], *,
                         root: int = 0) -> tuple[Array, Array, Array]:
    """Taylor models of ``J*`` (eq. 8) on the boxes, as :func:`a_matrix`: ``(coef (B, m, n, P), lo, hi)``;
    ``root``: the body whose frame the twists are expressed in (``dynamics.rooted_kinematics``)."""
    return generalized_jacobian_program(model, root).evaluate(space, input_models(space, lo, hi, axes))["J"]


_MODEL_CACHE: dict[tuple, tuple] = {}
"""``input_models``' per-coordinate models, by (space, var axes, coordinate, the bits of its
``(lo, hi)``): ``(cos row (P,), sin row (P,), cos rem lo, hi, sin rem lo, hi)``."""
_MODEL_CACHE_MAX = 8192
"""Entries before the cache is emptied (about 0.9 kB each at order 3 in 5 variables)."""


def input_models(space: TMSpace, lo: Array, hi: Array, axes: list[int]) -> tuple[Array, Array, Array]:
    """Taylor models of ``cos q_k`` then ``sin q_k`` on the boxes: ``(coef (B, 2n, P), lo, hi)``.

    Each element of ``variables`` and ``sincos`` depends on its own coordinate's
    ``(lo, hi)`` only, and the boxes of a search share few distinct ones per coordinate
    (they come from bisections of one grid): the models are made once per distinct pair
    (bit for bit, signed zeros included), kept (``_MODEL_CACHE``: a search meets each pair
    10 to 30 times over its batches) and gathered, the same arrays as on the whole batch
    (``tests/arith/test_tm_kernels.py``).
    """
    B, n = lo.shape
    P = space.size
    inverse, distinct = [], []
    for k in range(n):
        first, inv = distinct_rows(np.stack([lo[:, k], hi[:, k]], axis=1))
        inverse.append(inv)
        distinct.append(first)
    U = max((len(f) for f in distinct), default=0)
    small = np.empty((U, 2 * n, P))  # row u: pair u of each column, cos then sin
    rem_lo, rem_hi = np.empty((U, 2 * n)), np.empty((U, 2 * n))
    tag = (space.nvars, space.order, tuple(int(a) for a in axes))

    def place(u: int, k: int, entry: tuple) -> None:  # pair u of column k: its cos and sin models
        small[u, k], small[u, n + k], rem_lo[u, k], rem_hi[u, k], rem_lo[u, n + k], rem_hi[u, n + k] = entry

    keys, missing = [], []
    for k in range(n):
        f = distinct[k]
        ks = [(tag, k, a, b) for a, b in zip(lo[f, k].view(np.int64).tolist(), hi[f, k].view(np.int64).tolist())]
        miss = []
        for u, key in enumerate(ks):
            hit = _MODEL_CACHE.get(key)
            if hit is None:
                miss.append(u)
            else:
                place(u, k, hit)
        keys.append(ks)
        missing.append(miss)
    M = max((len(m) for m in missing), default=0)
    if M:
        # the missing pairs of every column in one batch (row i: the i-th missing pair of each column)
        pick = np.stack([np.resize(distinct[k][missing[k]] if missing[k] else distinct[k][:1], M) for k in range(n)], axis=1)
        cols = np.arange(n)
        sc, s_lo, s_hi, cc, c_lo, c_hi = sincos_of_variables(space, lo[pick, cols], hi[pick, cols], axes)  # (M, n, P), (M, n)
        if len(_MODEL_CACHE) + sum(len(m) for m in missing) > _MODEL_CACHE_MAX:
            _MODEL_CACHE.clear()
        for k in range(n):
            for i, u in enumerate(missing[k]):
                entry = (cc[i, k].copy(), sc[i, k].copy(), float(c_lo[i, k]), float(c_hi[i, k]),
                         float(s_lo[i, k]), float(s_hi[i, k]))
                _MODEL_CACHE[keys[k][u]] = entry
                place(u, k, entry)
    rows = np.stack(inverse, axis=1) if n else np.zeros((B, 0), dtype=np.int64)  # (B, n)
    flat = (np.concatenate([rows, rows], axis=1) * (2 * n) + np.arange(2 * n)).reshape(-1)  # into (U, 2n), cos then sin
    coef = np.take(small.reshape(U * 2 * n, P), flat, axis=0).reshape(B, 2 * n, P)
    rlo = np.take(rem_lo.reshape(-1), flat).reshape(B, 2 * n)
    rhi = np.take(rem_hi.reshape(-1), flat).reshape(B, 2 * n)
    return coef, rlo, rhi


def sincos_of_variables(space: TMSpace, lo: Array, hi: Array, axes: list[int]) -> tuple[Array, ...]:
    """``sincos(variables(space, lo, hi, var_axes=axes))`` as arrays, the same bits: ``(sin
    coef (B, n, P), sin rem lo, hi (B, n), cos coef, cos rem lo, hi)``.

    Every element of ``variables`` is affine, ``c + r x_j`` (or the point ``c``), so
    ``taylor_ops.sincos`` takes its affine branch; here that branch's interval parts (sin
    and cos of ``c`` and of ``c +- |r|``) run as there, in numpy, and its arithmetic in one
    compiled loop (``tm_kernels.affine_sincos``: the same operations, without a numpy pass
    per operation). Tested bit for bit against ``sincos`` (``tests/arith/test_tm_kernels.py``).
    """
    Q = variables(space, lo, hi, var_axes=axes)
    n, k, P = space.nvars, space.order, space.size
    if n == 0:
        S, C = sincos(Q)
        return (np.moveaxis(S.coeffs, 0, -1), S.rem.lo, S.rem.hi, np.moveaxis(C.coeffs, 0, -1), C.rem.lo, C.rem.hi)
    shape = lo.shape
    flat = Q.coeffs.reshape(P, -1)
    N = flat.shape[1]
    c0 = flat[0]
    rin = np.maximum(np.abs(Q.rem.lo), np.abs(Q.rem.hi)).reshape(-1)
    lin = flat[1 : n + 1]
    j = np.argmax(np.abs(lin), axis=0)
    cols = np.arange(N)
    r = np.ascontiguousarray(lin[j, cols])
    pt = Interval._make(c0, c0)
    s0, c0i = pt.sin(), pt.cos()
    bh = np.abs(r)
    xi_lo, xi_hi = rnd.sub_down(c0, bh), rnd.add_up(c0, bh)
    dmax = np.stack([_derivative_mag(xi_lo, xi_hi, f, k + 1) for f in ("sin", "cos")])
    dlo = np.empty((2, k + 1, N))
    dhi = np.empty((2, k + 1, N))
    for f, func in enumerate(("sin", "cos")):
        for i in range(k + 1):
            dlo[f, i], dhi[f, i] = _deriv(s0, c0i, func, i)
    consts = _sincos_constants(k)
    coef = np.empty((2, k + 1, N))
    err = np.empty((2, N))
    tk.affine_sincos(r, np.ascontiguousarray(rin), dlo, dhi, dmax, *consts, coef, err)
    out = np.zeros((2, P, N))
    for i in range(k + 1):
        out[:, space.power_index[j, i] if i else 0, cols] = coef[:, i]
    res = np.moveaxis(out.reshape((2, P) + shape), 1, -1)  # (2, B, n, P)
    e = err.reshape((2,) + shape)
    return res[0], -e[0], e[0], res[1], -e[1], e[1]


@functools.lru_cache(maxsize=None)
def _sincos_constants(k: int) -> tuple[Array, Array, Array, Array]:
    """``affine_sincos``' constants for order ``k``: ``fl(1 / i!)``, upper bounds of ``1 / i!``
    (``i <= k + 1``), ``gamma_(i + 2)`` and ``(i + 2) eta`` (``i <= k``), as ``taylor_ops`` has them."""
    invf = np.array([1.0 / _FACT[i] for i in range(k + 2)])
    invf_up = np.array([_inv_fact_up(i) for i in range(k + 2)])
    gam = np.array([rnd.gamma(i + 2) for i in range(k + 1)])
    etas = np.array([(i + 2) * rnd.ETA for i in range(k + 1)])
    return invf, invf_up, gam, etas


def a_matrix(model: Any, space: TMSpace, lo: Array, hi: Array, axes: list[int]) -> tuple[Array, Array, Array]:
    """Taylor models of ``A = [[M_b, M_bm], [J_b, J_m]]`` on boxes ``lo, hi (B, n)`` whose
    coordinates ``axes`` are the variables: ``(coef (B, d, d, P), lo (B, d, d), hi (B, d, d))``."""
    return a_matrix_program(model).evaluate(space, input_models(space, lo, hi, axes))["A"]
