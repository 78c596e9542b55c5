"""The generic robot code, recorded once and replayed on interval boxes by a compiled loop.

``dynamics.system_matrices`` on ``Interval`` arrays runs a few hundred numpy operations
per batch, each one pass over memory. Here the same function is *traced* once per model:
it runs on a ``TapeArray`` (a numpy object array of symbolic scalars that records every
``+``, ``-``, ``*`` and unary minus), which yields a straight-line program over scalars.
``evaluate`` then runs that program box by box in one compiled (numba) loop, every
operation with the outward rounding of ``interval_kernels`` (the very ``_add1``,
``_mul1``... of the vectorized interval path), so each result encloses its exact value:
the program is the generic code's own sequence of interval operations, not a second
hand-written copy of the robot. Constants enter as exact point intervals (as in
``Interval._stack``); a product of a node with itself is the tighter interval square.

The trace starts from the interval cosines and sines of the box coordinates, which
``Interval.cos``/``Interval.sin`` compute, vectorized, before the replay.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import fields, is_dataclass
from typing import Any

import numba
from smap_core import _kernel_cache  # noqa: F401  (before any kernel: the kernel cache's place, the CPU)
import numpy as np

from smap_core.arith import interval_kernels as ik
from smap_core.arith.interval import Interval

Array = np.ndarray

# Opcodes. Every operation writes one new slot; slots 0 .. 2n-1 hold cos q_k, sin q_k.
CONST, ADD, SUB, MUL, NEG, ADDC, MULC, CSUB, SQR, RECIP = range(10)


class _Recorder:
    """The program being recorded: ``(op, a, b, c)`` rows, ``c`` a float constant."""

    def __init__(self, n_inputs: int):
        self.n_inputs = n_inputs
        self.rows: list[tuple[int, int, int, float]] = []
        self.consts: dict[bytes, Node] = {}

    def emit(self, op: int, a: int = -1, b: int = -1, c: float = 0.0) -> Node:
        self.rows.append((op, a, b, c))
        return Node(self, self.n_inputs + len(self.rows) - 1)

    def const(self, c: float) -> Node:
        """The exact point interval ``[c, c]``, one slot per distinct float (bit pattern)."""
        key = np.float64(c).tobytes()  # tells -0.0 from 0.0
        if key not in self.consts:
            self.consts[key] = self.emit(CONST, c=float(c))
        return self.consts[key]


def _is_number(x: Any) -> bool:
    return isinstance(x, (float, int, np.floating, np.integer))


class Node:
    """A symbolic scalar: a slot of the program."""

    __slots__ = ("rec", "slot")

    def __init__(self, rec: _Recorder, slot: int):
        self.rec, self.slot = rec, slot

    def _other(self, o: Any) -> Node | float:
        if isinstance(o, Node):
            if o.rec is not self.rec:
                raise ValueError("nodes of two different recordings")
            return o
        if _is_number(o):
            return float(o)
        return NotImplemented

    def __add__(self, o: Any) -> Any:
        o = self._other(o)
        if o is NotImplemented:
            return o
        if isinstance(o, Node):
            return self.rec.emit(ADD, self.slot, o.slot)
        return self.rec.emit(ADDC, self.slot, c=o)

    __radd__ = __add__

    def __sub__(self, o: Any) -> Any:
        o = self._other(o)
        if o is NotImplemented:
            return o
        if isinstance(o, Node):
            return self.rec.emit(SUB, self.slot, o.slot)
        return self.rec.emit(ADDC, self.slot, c=-o)  # x - c = x + (-c): IEEE negation is exact

    def __rsub__(self, o: Any) -> Any:
        o = self._other(o)
        if o is NotImplemented:
            return o
        return self.rec.emit(CSUB, self.slot, c=o)

    def __mul__(self, o: Any) -> Any:
        o = self._other(o)
        if o is NotImplemented:
            return o
        if isinstance(o, Node):
            if o is self:
                return self.rec.emit(SQR, self.slot)
            return self.rec.emit(MUL, self.slot, o.slot)
        return self.rec.emit(MULC, self.slot, c=o)

    __rmul__ = __mul__

    def __neg__(self) -> Node:
        return self.rec.emit(NEG, self.slot)

    def reciprocal(self) -> Node:
        """``1 / x`` (``algebra.reciprocal``): the interval division ``[1, 1] / x`` on replay."""
        return self.rec.emit(RECIP, self.slot)


class _Angle:
    """A box coordinate: only its cosine and sine enter the program (input slots)."""

    __slots__ = ("c", "s")

    def __init__(self, c: Node, s: Node):
        self.c, self.s = c, s

    def cos(self) -> Node:
        return self.c

    def sin(self) -> Node:
        return self.s


def _map(fn: Callable[[Any], Any], x: np.ndarray) -> np.ndarray:
    out = np.empty(x.shape, dtype=object)
    for idx in np.ndindex(x.shape):
        out[idx] = fn(x[idx])
    return out


def _wrap(x: Any) -> Any:
    return TapeArray(x) if isinstance(x, np.ndarray) and x.dtype == object else x


def _unwrap(x: Any) -> Any:
    return x.a if isinstance(x, TapeArray) else x


class TapeArray:
    """An object array of ``Node`` with the array interface the generic robot code uses.

    Not an ``ndarray``: ``algebra.is_float`` is False for it, so the robot code takes the
    generic (interval / Taylor-model) branches, and numpy defers mixed operations to it
    (``__array_ufunc__ = None``).
    """

    __array_ufunc__ = None

    def __init__(self, a: Any):
        # numpy returns scalars from operations on 0-d object arrays: keep arrays
        self.a = a if isinstance(a, np.ndarray) else np.asarray(a, dtype=object)

    shape = property(lambda self: self.a.shape)
    ndim = property(lambda self: self.a.ndim)

    def __getitem__(self, idx: Any) -> Any:
        return _wrap(np.asarray(self.a[idx], dtype=object))

    def __add__(self, o: Any) -> TapeArray:
        return TapeArray(self.a + _unwrap(o))

    def __radd__(self, o: Any) -> TapeArray:
        return TapeArray(_unwrap(o) + self.a)

    def __sub__(self, o: Any) -> TapeArray:
        return TapeArray(self.a - _unwrap(o))

    def __rsub__(self, o: Any) -> TapeArray:
        return TapeArray(_unwrap(o) - self.a)

    def __mul__(self, o: Any) -> TapeArray:
        return TapeArray(self.a * _unwrap(o))

    def __rmul__(self, o: Any) -> TapeArray:
        return TapeArray(_unwrap(o) * self.a)

    def __neg__(self) -> TapeArray:
        return TapeArray(-self.a)

    def reciprocal(self) -> TapeArray:
        return TapeArray(_map(lambda e: e.reciprocal(), self.a))

    def __matmul__(self, o: Any) -> TapeArray:
        return TapeArray(np.matmul(self.a, np.asarray(_unwrap(o), dtype=object)))

    def __rmatmul__(self, o: Any) -> TapeArray:
        return TapeArray(np.matmul(np.asarray(_unwrap(o), dtype=object), self.a))

    def cos(self) -> TapeArray:
        return TapeArray(_map(lambda e: e.cos(), self.a))

    def sin(self) -> TapeArray:
        return TapeArray(_map(lambda e: e.sin(), self.a))

    def swapaxes(self, axis1: int, axis2: int) -> TapeArray:
        return TapeArray(np.swapaxes(self.a, axis1, axis2))

    @classmethod
    def _promote(cls, items: Sequence[Any], rec: _Recorder) -> list[np.ndarray]:
        out = []
        for item in items:
            if isinstance(item, TapeArray):
                out.append(item.a)
            else:  # a float array: exact point constants, as Interval._stack promotes them
                f = np.asarray(item, dtype=float)
                out.append(_map(rec.const, f))
        return out

    @staticmethod
    def _recorder(items: Sequence[Any]) -> _Recorder:
        for item in items:
            if isinstance(item, TapeArray) and item.a.size:
                return item.a.flat[0].rec
        raise ValueError("no recorded operand")

    @classmethod
    def _stack(cls, items: Sequence[Any], axis: int = 0) -> TapeArray:
        return TapeArray(np.stack(cls._promote(items, cls._recorder(items)), axis=axis))

    @classmethod
    def _concatenate(cls, items: Sequence[Any], axis: int = 0) -> TapeArray:
        return TapeArray(np.concatenate(cls._promote(items, cls._recorder(items)), axis=axis))


class Program:
    """A recorded straight-line interval program: ``n`` coordinates in, named arrays out."""

    def __init__(self, n: int, rows: list[tuple[int, int, int, float]], outputs: dict[str, np.ndarray]):
        # Keep only what the outputs need, renumbered (dead-code elimination).
        n_in = 2 * n
        need = np.zeros(n_in + len(rows), dtype=bool)
        for slots in outputs.values():
            need[slots.ravel()] = True
        for i in range(len(rows) - 1, -1, -1):
            if need[n_in + i]:
                op, a, b, _ = rows[i]
                if a >= 0:
                    need[a] = True
                if b >= 0:
                    need[b] = True
        new = np.full(len(need), -1, dtype=np.int64)
        new[:n_in] = np.arange(n_in)
        kept = [i for i in range(len(rows)) if need[n_in + i]]
        new[n_in + np.array(kept, dtype=np.int64)] = n_in + np.arange(len(kept))
        self.n = n
        self.op = np.array([rows[i][0] for i in kept], dtype=np.int64)
        self.a = np.array([new[rows[i][1]] if rows[i][1] >= 0 else -1 for i in kept], dtype=np.int64)
        self.b = np.array([new[rows[i][2]] if rows[i][2] >= 0 else -1 for i in kept], dtype=np.int64)
        self.c = np.array([rows[i][3] for i in kept], dtype=np.float64)
        self.shapes = {k: v.shape for k, v in outputs.items()}
        self.out = np.concatenate([new[v.ravel()] for v in outputs.values()]) if outputs else np.zeros(0, np.int64)
        self.n_slots = n_in + len(kept)
        self._physical = None

    def physical(self) -> tuple[Array, Array, Array, Array, Array, Array, int]:
        """The program as :func:`_run` computes it: ``(op, a, b, c, dst, out, n)``.

        A row that repeats an earlier one (the same operation on the same operands, the
        same constant's bits) is dropped and its readers read the earlier result: each
        operation is a function of its operands alone, so the values are the same bits
        (the generic code recomputes about a tenth of its values). The slots are
        renumbered so that a slot is used again once its last reader has run (``n`` slots
        in all instead of ``n_slots``: spatial6's ``system_matrices`` in a few hundred,
        not thousands, so one block of boxes stays in the core's cache); a row's result
        goes to a slot that none of its operands holds. The outputs are those of the
        numbering ``2 n + row``, bit for bit."""
        if self._physical is not None:
            return self._physical
        n_in = 2 * self.n
        alias = np.arange(n_in + len(self.op), dtype=np.int64)
        seen: dict[tuple, int] = {}
        rows = []  # (logical row, operands after aliasing)
        for r in range(len(self.op)):
            a, b = int(self.a[r]), int(self.b[r])
            a = int(alias[a]) if a >= 0 else -1
            b = int(alias[b]) if b >= 0 else -1
            key = (int(self.op[r]), a, b, float(self.c[r]).hex())
            if key in seen:
                alias[n_in + r] = seen[key]
                continue
            seen[key] = n_in + r
            rows.append((r, a, b))
        outs = alias[self.out]
        last: dict[int, int] = {}  # logical slot -> the last kept row that reads it
        for k, (_, a, b) in enumerate(rows):
            for x in (a, b):
                if x >= 0:
                    last[x] = k
        for x in outs.tolist():  # the outputs live to the end
            last[x] = len(rows)
        where: dict[int, int] = {s: s for s in range(n_in)}
        free = [s for s in range(n_in) if s not in last]
        top = n_in
        K = len(rows)
        pa, pb, dst = (np.empty(K, dtype=np.int64) for _ in range(3))
        for k, (r, a, b) in enumerate(rows):
            pa[k] = where[a] if a >= 0 else -1
            pb[k] = where[b] if b >= 0 else -1
            if free:
                t = free.pop()
            else:
                t, top = top, top + 1
            where[n_in + r] = dst[k] = t
            for x in {a, b}:
                if x >= 0 and last[x] == k:
                    free.append(where[x])
            if n_in + r not in last:  # never read
                free.append(t)
        keep = np.array([r for r, _, _ in rows], dtype=np.int64)
        self._physical = (np.ascontiguousarray(self.op[keep]), pa, pb, np.ascontiguousarray(self.c[keep]), dst,
                          np.array([where[int(x)] for x in outs], dtype=np.int64), top)
        return self._physical

    def __len__(self) -> int:
        return len(self.op)

    def evaluate(self, Q: Interval) -> dict[str, Interval]:
        """Run on boxes ``Q`` (an ``Interval`` of shape ``(B, n)``): the outputs, batched."""
        if Q.ndim != 2 or Q.shape[-1] != self.n:
            raise ValueError(f"expected boxes of shape (B, {self.n}), got {Q.shape}")
        C, S = Q.cos(), Q.sin()
        lo = np.ascontiguousarray(np.concatenate([C.lo, S.lo], axis=1), dtype=np.float64)
        hi = np.ascontiguousarray(np.concatenate([C.hi, S.hi], axis=1), dtype=np.float64)
        B = lo.shape[0]
        out_lo = np.empty((B, len(self.out)))
        out_hi = np.empty((B, len(self.out)))
        _run(*self.physical(), lo, hi, out_lo, out_hi)
        result, start = {}, 0
        for name, shape in self.shapes.items():
            size = int(np.prod(shape))
            part = slice(start, start + size)
            result[name] = Interval._make(out_lo[:, part].reshape((B, *shape)), out_hi[:, part].reshape((B, *shape)))
            start += size
        return result


def record(fn: Callable[[Any], Any], n: int) -> Program:
    """Trace ``fn(q)`` for ``q`` of shape ``(n,)``; ``fn`` returns a dataclass or dict of arrays."""
    rec = _Recorder(2 * n)
    q = np.empty(n, dtype=object)
    for k in range(n):
        q[k] = _Angle(Node(rec, k), Node(rec, n + k))
    result = fn(TapeArray(q))
    items = {f.name: getattr(result, f.name) for f in fields(result)} if is_dataclass(result) else dict(result)
    outputs = {}
    for name, value in items.items():
        arr = value.a if isinstance(value, TapeArray) else np.asarray(value, dtype=float)
        slots = np.empty(arr.shape, dtype=np.int64)
        for idx in np.ndindex(arr.shape):
            e = arr[idx]
            slots[idx] = (e if isinstance(e, Node) else rec.const(e)).slot
        outputs[name] = slots
    return Program(n, rec.rows, outputs)


BLOCK = 64
"""Boxes per pass of the program: each operation runs over a block of boxes (one dispatch
per operation and block, inner loops over contiguous slots). With the slots reused
(``Program.physical``) a wider block pays: the proofs of a sign at points, 2.02 / 7.63 us
per point (planar3 / spatial6) at 32, 1.83 / 7.20 at 64, 1.82 / 7.27 at 128."""


@ik._jit
def _run(op: Array, a: Array, b: Array, c: Array, dst: Array, out: Array, n_slots: int, in_lo: Array, in_hi: Array, out_lo: Array,
         out_hi: Array) -> None:
    """Row ``k`` reads slots ``a[k]``, ``b[k]`` and writes slot ``dst[k]`` (``Program.physical``)."""
    B, n_in = in_lo.shape
    K = BLOCK
    lo = np.empty((n_slots, K))
    hi = np.empty((n_slots, K))
    for start in range(0, B, K):
        m = min(K, B - start)
        for i in range(n_in):
            for r in range(m):
                lo[i, r] = in_lo[start + r, i]
                hi[i, r] = in_hi[start + r, i]
        for k in range(op.size):
            o = op[k]
            i = a[k]
            j = b[k]
            t = dst[k]
            cc = c[k]
            if o == MUL:
                for r in range(m):
                    lo[t, r], hi[t, r] = ik._mul1(lo[i, r], hi[i, r], lo[j, r], hi[j, r])
            elif o == ADD:
                for r in range(m):
                    lo[t, r], hi[t, r] = ik._add1(lo[i, r], hi[i, r], lo[j, r], hi[j, r])
            elif o == SUB:
                for r in range(m):
                    lo[t, r], hi[t, r] = ik._sub1(lo[i, r], hi[i, r], lo[j, r], hi[j, r])
            elif o == MULC:
                for r in range(m):
                    lo[t, r], hi[t, r] = ik._mul_point1(lo[i, r], hi[i, r], cc)
            elif o == ADDC:
                for r in range(m):
                    lo[t, r], hi[t, r] = ik._add1(lo[i, r], hi[i, r], cc, cc)
            elif o == CSUB:
                for r in range(m):
                    lo[t, r], hi[t, r] = ik._sub1(cc, cc, lo[i, r], hi[i, r])
            elif o == NEG:
                for r in range(m):
                    lo[t, r] = -hi[i, r]
                    hi[t, r] = -lo[i, r]
            elif o == SQR:
                for r in range(m):
                    lo[t, r], hi[t, r] = ik._square1(lo[i, r], hi[i, r])
            elif o == RECIP:
                for r in range(m):
                    lo[t, r], hi[t, r] = ik._div1(1.0, 1.0, lo[i, r], hi[i, r])
            else:  # CONST
                for r in range(m):
                    lo[t, r] = cc
                    hi[t, r] = cc
        for jj in range(out.size):
            s_ = out[jj]
            for r in range(m):
                out_lo[start + r, jj] = lo[s_, r]
                out_hi[start + r, jj] = hi[s_, r]


_PROGRAMS: dict[int, tuple[Any, Program]] = {}
"""``id(model) -> (model, program of system_matrices)``; the model is kept so its id stays its own."""


def system_matrices(model: Any, Q: Interval) -> Any:
    """``dynamics.system_matrices(model, Q)`` for interval boxes ``Q (B, n)``, replayed."""
    from smap_core.robot import dynamics

    entry = _PROGRAMS.get(id(model))
    if entry is None:
        entry = _PROGRAMS[id(model)] = (model, record(lambda q: dynamics.system_matrices(model, q), model.n))
    out = entry[1].evaluate(Q)
    return dynamics.SystemMatrices(out["M_b"], out["M_bm"], out["J_b"], out["J_m"])


_A_PROGRAMS: dict[int, tuple[Any, Program]] = {}
"""``id(model) -> (model, program of a_matrix)``, as ``_PROGRAMS``."""


def a_matrix(model: Any, Q: Interval) -> Interval:
    """``dynamics.a_matrix(model, Q)`` (``[[M_b, M_bm], [J_b, J_m]]``) for interval boxes
    ``Q (B, n)``, replayed: the blocks of :func:`system_matrices`, bit for bit (the same
    operations), written in place instead of concatenated afterwards."""
    from smap_core.robot import dynamics

    entry = _A_PROGRAMS.get(id(model))
    if entry is None:
        entry = _A_PROGRAMS[id(model)] = (model, record(lambda q: {"A": dynamics.a_matrix(model, q)}, model.n))
    return entry[1].evaluate(Q)["A"]
