"""Compiled (numba) kernels for the elementwise hot operations of ``smap_core.arith.interval``.

``Interval`` runs ``+``, ``-``, ``*``, ``/``, ``square``, ``sin`` and ``cos`` through these
kernels when the operands are large (``interval.COMPILED_MIN_SIZE`` elements or more)
float64 arrays that are C-contiguous, writeable and all of the result's shape, or scalars
(0-d or one-element arrays, Python floats).  Anything else (broadcasting other than
against a scalar, strided views, read-only arrays, small arrays) takes the numpy path.

Guarantee: each kernel computes *the same floating-point operations* as the numpy kernel
of ``smap_core.arith.interval`` it replaces (``_add_k``, ``_sub_k``, ``_mul_k``,
``_mul_point_k``, ``_div_k``, ``_square_k``, ``_trig_k``), in one pass per element instead
of one pass per operation, so the inclusion proofs of that module apply unchanged:

* outward rounding is ``rounding.down1`` / ``up1`` / ``lib_down1`` / ``lib_up1`` /
  ``div_pi_down1`` / ``div_pi_up1``, the scalar forms of the array functions, compiled
  here (the formulas live only in ``smap_core.arith.rounding``);
* ``fastmath=False`` (numba's default, stated explicitly): LLVM may neither reassociate
  nor contract ``a * b + c`` into an FMA (``tests/arith/test_interval.py`` checks the machine
  code for FMA instructions), keeps IEEE NaN/inf semantics and subnormals (no
  flush-to-zero), and runs in the default round-to-nearest mode;
* ``error_model="numpy"``: a division by zero gives IEEE inf/NaN as in numpy instead of
  raising;
* NaN is handled as numpy does: the hull of the corner products ignores NaN corners
  (``np.fmin`` / ``np.fmax`` semantics: a NaN operand yields the other one), a NaN left
  for ``down`` / ``up`` becomes the trivial bound ``-inf`` / ``+inf`` (``0 * inf``,
  ``inf - inf``, overflow ``inf`` rounded); ``np.minimum`` / ``np.maximum`` semantics
  where the numpy kernel uses those.  Which of ``+0`` and ``-0`` a min/max returns may
  differ, but ``down``/``up``/``lib_down``/``lib_up`` map both zeros to the same bound.
* ``sin`` / ``cos`` call ``math.sin`` / ``math.cos``, which numba lowers to the C
  library's ``sin`` / ``cos`` (LLVM intrinsics, no SVML vector variants without the
  SVML-patched LLVM; numba's SVML use is off here): the same glibc functions numpy's
  ``np.sin`` / ``np.cos`` call for float64 on this build.  Either way the library margin
  ``rounding.LIB_REL`` / ``LIB_ABS_TRIG`` covers the documented error (<= 1 ulp glibc,
  <= 4 ulp SVML), and ``tests/arith/test_rounding.py`` checks the compiled functions against
  python-flint ``arb`` like the numpy ones.  Where the interval is wider than 7 (so it
  holds a maximum and a minimum), or has an argument beyond ``SIN_COS_MAX_ARG``, no
  library call is made: the numpy kernel's result there is exactly ``[-1, 1]`` whatever
  finite values the library returns (its clamp ``max(r - 4, -1)`` of a value
  ``r <= 1 + 2^-47`` is ``-1``; likewise ``min(r + 4, 1) = 1``), so skipping changes no bit.

Because every step is the same correctly rounded operation on the same operands, the
results are bit-identical to the numpy path (for sin/cos: wherever numba's and numpy's
library return the same values, as they do here); ``tests/arith/test_interval.py`` checks
this on large random arrays of every magnitude regime (subnormals, overflow, infinite
bounds, ``0 * inf``), and containment against ``arb`` independently.  The results' ``lo``
and ``hi`` are the two rows of one ``(2, n)`` block (fewer page faults, see ``_run``), so
keeping only one of them keeps both alive.

Threads: ``set_threads(n)`` splits arrays of at least ``THREAD_MIN_SIZE`` elements into
``n`` slices run concurrently (the kernels release the GIL; a private thread pool,
recreated after ``fork``).  The default is one thread: smap's searches already run one
process per core, and on a loaded machine a second thread rarely helps.  Slicing never
changes a result bit (the kernels are elementwise).

Caching: the kernels are compiled on first use and cached on disk (``cache=True``; the
first compilation takes several seconds; later, a process's first kernel call costs about
half a second while numba sets up its code generator, the others milliseconds).
Where the cache lives and when it is stale (any edit of a kernel module, ``rounding.py``
included, whose functions these kernels inline): ``smap_core._kernel_cache``.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numba
from smap_core import _kernel_cache  # noqa: F401  (before any kernel: the kernel cache's place, the CPU)
import numpy as np
from numpy.typing import NDArray

from smap_core.arith import rounding as rnd
from smap_core.errors import SmapError

__all__ = ["THREAD_MIN_SIZE", "binary", "get_threads", "library_values", "mul_point", "set_threads", "square", "trig"]

Array = NDArray[np.float64]

_jit = numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
# helpers are inlined into the loops at numba-IR level (so LLVM can vectorize the loops)
_inline = numba.njit(fastmath=False, error_model="numpy", inline="always")

_down = _inline(rnd.down1)
_up = _inline(rnd.up1)
_lib_down = _inline(rnd.lib_down1)
_lib_up = _inline(rnd.lib_up1)
_div_pi_down = _inline(rnd.div_pi_down1)
_div_pi_up = _inline(rnd.div_pi_up1)

_ABS_TRIG = rnd.LIB_ABS_TRIG
_MAX_ARG = rnd.SIN_COS_MAX_ARG


# --------------------------------------------------------------------- numpy's min/max semantics
@_inline
def _fmin(a: float, b: float) -> float:
    """``np.fmin``: the smaller value, ignoring a NaN operand (NaN only if both are)."""
    if a != a:
        return b
    if b != b or a <= b:
        return a
    return b


@_inline
def _fmax(a: float, b: float) -> float:
    """``np.fmax``: the larger value, ignoring a NaN operand."""
    if a != a:
        return b
    if b != b or a >= b:
        return a
    return b


@_inline
def _minimum(a: float, b: float) -> float:
    """``np.minimum``: NaN-propagating minimum."""
    if a != a or a <= b:
        return a
    return b


@_inline
def _maximum(a: float, b: float) -> float:
    """``np.maximum``: NaN-propagating maximum."""
    if a != a or a >= b:
        return a
    return b


# --------------------------------------------------------------------- one element
@_inline
def _add1(alo: float, ahi: float, blo: float, bhi: float) -> tuple[float, float]:
    return _down(alo + blo), _up(ahi + bhi)


@_inline
def _sub1(alo: float, ahi: float, blo: float, bhi: float) -> tuple[float, float]:
    return _down(alo - bhi), _up(ahi - blo)


@_inline
def _mul1(alo: float, ahi: float, blo: float, bhi: float) -> tuple[float, float]:
    p1 = alo * blo
    p2 = alo * bhi
    p3 = ahi * blo
    p4 = ahi * bhi
    lo = _fmin(_fmin(_fmin(p1, p2), p3), p4)
    hi = _fmax(_fmax(_fmax(p1, p2), p3), p4)
    return _down(lo), _up(hi)


@_inline
def _mul_point1(alo: float, ahi: float, c: float) -> tuple[float, float]:
    p1 = alo * c
    p2 = ahi * c
    return _down(_fmin(p1, p2)), _up(_fmax(p1, p2))


@_inline
def _div1(alo: float, ahi: float, blo: float, bhi: float) -> tuple[float, float]:
    if blo <= 0.0 and bhi >= 0.0:
        # 0 in the divisor: the entire line (the numpy kernel overwrites these elements)
        return -math.inf, math.inf
    q1 = alo / blo
    q2 = alo / bhi
    q3 = ahi / blo
    q4 = ahi / bhi
    lo = _fmin(_fmin(q1, q2), _fmin(q3, q4))
    hi = _fmax(_fmax(q1, q2), _fmax(q3, q4))
    return _down(lo), _up(hi)


@_inline
def _square1(lo: float, hi: float) -> tuple[float, float]:
    alo = abs(lo)
    ahi = abs(hi)
    mig = 0.0 if (lo <= 0.0 and hi >= 0.0) else _minimum(alo, ahi)
    mag = _maximum(alo, ahi)
    return _maximum(_down(mig * mig), 0.0), _up(mag * mag)


@_inline
def _trig_values1(lo: float, hi: float, shift: float) -> tuple[float, float]:
    """The library values ``f(lo)``, ``f(hi)`` (sin for ``shift != 0``, else cos) that
    ``_trig1`` needs; ``0.0, 0.0`` where it does not need them: beyond ``SIN_COS_MAX_ARG``,
    and where ``fl(hi - lo) >= 7`` (then ``hi - lo > 2 pi``, so ``floor(H) - ceil(L) >
    H - L - 2 >= 0``: two critical points, and the result is ``[-1, 1]`` for any finite
    values; see the module docstring)."""
    if hi - lo >= 7.0 or _maximum(abs(lo), abs(hi)) > _MAX_ARG:
        return 0.0, 0.0
    if shift != 0.0:
        return math.sin(lo), math.sin(hi)
    return math.cos(lo), math.cos(hi)


@_inline
def _trig1(lo: float, hi: float, shift: float, f_lo: float, f_hi: float) -> tuple[float, float]:
    """Range of ``cos(x - shift pi)`` over ``[lo, hi]`` from the library values ``f_lo``,
    ``f_hi`` at the endpoints, as ``interval._trig_k``."""
    L = _div_pi_down(lo, shift)
    H = _div_pi_up(hi, shift)
    jlo = np.ceil(L)
    jhi = np.floor(H)
    half = jlo * 0.5
    jlo_even = np.floor(half) == half
    has_two = jhi > jlo
    has_one = jhi >= jlo
    has_max = has_one and (has_two or jlo_even)
    has_min = has_one and (has_two or not jlo_even)
    rlo = _lib_down(_minimum(f_lo, f_hi), _ABS_TRIG)
    rhi = _lib_up(_maximum(f_lo, f_hi), _ABS_TRIG)
    rlo = _maximum(rlo - (4.0 if has_min else 0.0), -1.0)
    rhi = _minimum(rhi + (4.0 if has_max else 0.0), 1.0)
    if _maximum(abs(lo), abs(hi)) > _MAX_ARG:
        return -1.0, 1.0  # the library is not trusted there (nor at infinite bounds)
    return rlo, rhi


# --------------------------------------------------------------------- loops
# Suffixes: v = a contiguous array operand (lo and hi arrays), s = a scalar operand.
@_jit
def _add_vv(alo: Array, ahi: Array, blo: Array, bhi: Array, lo: Array, hi: Array) -> None:
    for i in range(lo.size):
        lo[i], hi[i] = _add1(alo[i], ahi[i], blo[i], bhi[i])


@_jit
def _add_vs(alo: Array, ahi: Array, blo: float, bhi: float, lo: Array, hi: Array) -> None:
    for i in range(lo.size):
        lo[i], hi[i] = _add1(alo[i], ahi[i], blo, bhi)


@_jit
def _sub_vv(alo: Array, ahi: Array, blo: Array, bhi: Array, lo: Array, hi: Array) -> None:
    for i in range(lo.size):
        lo[i], hi[i] = _sub1(alo[i], ahi[i], blo[i], bhi[i])


@_jit
def _sub_vs(alo: Array, ahi: Array, blo: float, bhi: float, lo: Array, hi: Array) -> None:
    for i in range(lo.size):
        lo[i], hi[i] = _sub1(alo[i], ahi[i], blo, bhi)


@_jit
def _sub_sv(alo: float, ahi: float, blo: Array, bhi: Array, lo: Array, hi: Array) -> None:
    for i in range(lo.size):
        lo[i], hi[i] = _sub1(alo, ahi, blo[i], bhi[i])


@_jit
def _mul_vv(alo: Array, ahi: Array, blo: Array, bhi: Array, lo: Array, hi: Array) -> None:
    for i in range(lo.size):
        lo[i], hi[i] = _mul1(alo[i], ahi[i], blo[i], bhi[i])


@_jit
def _mul_vs(alo: Array, ahi: Array, blo: float, bhi: float, lo: Array, hi: Array) -> None:
    for i in range(lo.size):
        lo[i], hi[i] = _mul1(alo[i], ahi[i], blo, bhi)


@_jit
def _mul_point_vv(alo: Array, ahi: Array, c: Array, lo: Array, hi: Array) -> None:
    for i in range(lo.size):
        lo[i], hi[i] = _mul_point1(alo[i], ahi[i], c[i])


@_jit
def _mul_point_vs(alo: Array, ahi: Array, c: float, lo: Array, hi: Array) -> None:
    for i in range(lo.size):
        lo[i], hi[i] = _mul_point1(alo[i], ahi[i], c)


@_jit
def _div_vv(alo: Array, ahi: Array, blo: Array, bhi: Array, lo: Array, hi: Array) -> None:
    for i in range(lo.size):
        lo[i], hi[i] = _div1(alo[i], ahi[i], blo[i], bhi[i])


@_jit
def _div_vs(alo: Array, ahi: Array, blo: float, bhi: float, lo: Array, hi: Array) -> None:
    for i in range(lo.size):
        lo[i], hi[i] = _div1(alo[i], ahi[i], blo, bhi)


@_jit
def _div_sv(alo: float, ahi: float, blo: Array, bhi: Array, lo: Array, hi: Array) -> None:
    for i in range(lo.size):
        lo[i], hi[i] = _div1(alo, ahi, blo[i], bhi[i])


@_jit
def _square_v(xlo: Array, xhi: Array, lo: Array, hi: Array) -> None:
    for i in range(lo.size):
        lo[i], hi[i] = _square1(xlo[i], xhi[i])


@_jit
def _trig_v(xlo: Array, xhi: Array, shift: float, lo: Array, hi: Array) -> None:
    # two passes: the library calls alone, then the rest vectorized (20% faster)
    for i in range(lo.size):
        lo[i], hi[i] = _trig_values1(xlo[i], xhi[i], shift)
    for i in range(lo.size):
        lo[i], hi[i] = _trig1(xlo[i], xhi[i], shift, lo[i], hi[i])


@_jit
def _sin_values(x: Array, out: Array) -> None:
    """The compiled library ``sin`` (what ``_trig1`` calls), for testing its margin."""
    for i in range(x.size):
        out[i] = math.sin(x[i])


@_jit
def _cos_values(x: Array, out: Array) -> None:
    """The compiled library ``cos``, for testing its margin."""
    for i in range(x.size):
        out[i] = math.cos(x[i])


def library_values(fname: str, x: Array) -> Array:
    """``sin`` or ``cos`` of a contiguous float64 array as the compiled kernels compute it."""
    x = np.ascontiguousarray(x, dtype=np.float64).reshape(-1)
    out = np.empty_like(x)
    (_sin_values if fname == "sin" else _cos_values)(x, out)
    return out


# --------------------------------------------------------------------- batched matrix products
@_jit
def _matmul_ii(alo: Array, ahi: Array, blo: Array, bhi: Array, f: float, k_eta: float, lo: Array, hi: Array) -> None:
    """``interval._matmul_infsup`` of Interval ``(NA, m, k)`` by Interval ``(NB, k, n)``
    (``NA``, ``NB`` either 1 or the batch): per entry the corner products, their min and
    max in ``_corner_products``' order, summed left to right like ``rounding._sums``,
    then ``rounding.sum_down`` / ``sum_up``'s error term ``up(up(sum|.| f) + k eta)``."""
    N = lo.shape[0]
    m, k = alo.shape[1], alo.shape[2]
    n = blo.shape[2]
    for t in range(N):
        ta = t if alo.shape[0] > 1 else 0
        tb = t if blo.shape[0] > 1 else 0
        for i in range(m):
            for j in range(n):
                s_lo = 0.0
                a_lo = 0.0
                s_hi = 0.0
                a_hi = 0.0
                for q in range(k):
                    x0, x1 = alo[ta, i, q], ahi[ta, i, q]
                    y0, y1 = blo[tb, q, j], bhi[tb, q, j]
                    p1 = x0 * y0
                    p2 = x0 * y1
                    p3 = x1 * y0
                    p4 = x1 * y1
                    pl = _fmin(_fmin(_fmin(p1, p2), p3), p4)
                    ph = _fmax(_fmax(_fmax(p1, p2), p3), p4)
                    if q == 0:
                        s_lo, a_lo, s_hi, a_hi = pl, abs(pl), ph, abs(ph)
                    else:
                        s_lo += pl
                        a_lo += abs(pl)
                        s_hi += ph
                        a_hi += abs(ph)
                lo[t, i, j] = _down(s_lo - _up(_up(a_lo * f) + k_eta))
                hi[t, i, j] = _up(s_hi + _up(_up(a_hi * f) + k_eta))


@_jit
def _matmul_if(alo: Array, ahi: Array, b: Array, f: float, k_eta: float, lo: Array, hi: Array) -> None:
    """Interval ``(NA, m, k)`` by exact floats ``(NB, k, n)``: two corners per product."""
    N = lo.shape[0]
    m, k = alo.shape[1], alo.shape[2]
    n = b.shape[2]
    for t in range(N):
        ta = t if alo.shape[0] > 1 else 0
        tb = t if b.shape[0] > 1 else 0
        for i in range(m):
            for j in range(n):
                s_lo = 0.0
                a_lo = 0.0
                s_hi = 0.0
                a_hi = 0.0
                for q in range(k):
                    y = b[tb, q, j]
                    p1 = alo[ta, i, q] * y
                    p2 = ahi[ta, i, q] * y
                    pl = _fmin(p1, p2)
                    ph = _fmax(p1, p2)
                    if q == 0:
                        s_lo, a_lo, s_hi, a_hi = pl, abs(pl), ph, abs(ph)
                    else:
                        s_lo += pl
                        a_lo += abs(pl)
                        s_hi += ph
                        a_hi += abs(ph)
                lo[t, i, j] = _down(s_lo - _up(_up(a_lo * f) + k_eta))
                hi[t, i, j] = _up(s_hi + _up(_up(a_hi * f) + k_eta))


@_jit
def _matmul_fi(a: Array, blo: Array, bhi: Array, f: float, k_eta: float, lo: Array, hi: Array) -> None:
    """Exact floats ``(NA, m, k)`` by Interval ``(NB, k, n)``."""
    N = lo.shape[0]
    m, k = a.shape[1], a.shape[2]
    n = blo.shape[2]
    for t in range(N):
        ta = t if a.shape[0] > 1 else 0
        tb = t if blo.shape[0] > 1 else 0
        for i in range(m):
            for j in range(n):
                s_lo = 0.0
                a_lo = 0.0
                s_hi = 0.0
                a_hi = 0.0
                for q in range(k):
                    x = a[ta, i, q]
                    p1 = blo[tb, q, j] * x
                    p2 = bhi[tb, q, j] * x
                    pl = _fmin(p1, p2)
                    ph = _fmax(p1, p2)
                    if q == 0:
                        s_lo, a_lo, s_hi, a_hi = pl, abs(pl), ph, abs(ph)
                    else:
                        s_lo += pl
                        a_lo += abs(pl)
                        s_hi += ph
                        a_hi += abs(ph)
                lo[t, i, j] = _down(s_lo - _up(_up(a_lo * f) + k_eta))
                hi[t, i, j] = _up(s_hi + _up(_up(a_hi * f) + k_eta))


def matmul_infsup(a: tuple[Array, Array] | Array, b: tuple[Array, Array] | Array, batch: tuple[int, ...],
                  f: float, k_eta: float) -> tuple[Array, Array]:
    """The compiled ``interval._matmul_infsup``: ``a`` and ``b`` are ``(lo, hi)`` pairs of an
    Interval or one exact float array, shapes ``(*batch_a, m, k)`` and ``(*batch_b, k, n)``
    broadcasting to ``batch``. Returns ``(lo, hi)`` of shape ``(*batch, m, n)``."""
    nb = math.prod(batch)

    def flat(x: Array) -> Array:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 2:
            return np.ascontiguousarray(x)[None]
        return np.ascontiguousarray(np.broadcast_to(x, (*batch, *x.shape[-2:]))).reshape(nb, *x.shape[-2:])

    if isinstance(a, tuple) and isinstance(b, tuple):
        A0, A1, B0, B1 = flat(a[0]), flat(a[1]), flat(b[0]), flat(b[1])
        m, n = A0.shape[1], B0.shape[2]
        lo, hi = np.empty((nb, m, n)), np.empty((nb, m, n))
        _matmul_ii(A0, A1, B0, B1, f, k_eta, lo, hi)
    elif isinstance(a, tuple):
        A0, A1, B = flat(a[0]), flat(a[1]), flat(b)
        m, n = A0.shape[1], B.shape[2]
        lo, hi = np.empty((nb, m, n)), np.empty((nb, m, n))
        _matmul_if(A0, A1, B, f, k_eta, lo, hi)
    else:
        A, B0, B1 = flat(a), flat(b[0]), flat(b[1])
        m, n = A.shape[1], B0.shape[2]
        lo, hi = np.empty((nb, m, n)), np.empty((nb, m, n))
        _matmul_fi(A, B0, B1, f, k_eta, lo, hi)
    return lo.reshape(*batch, m, n), hi.reshape(*batch, m, n)


_LOOPS = (_matmul_ii, _matmul_if, _matmul_fi, _add_vv, _add_vs, _sub_vv, _sub_vs, _sub_sv, _mul_vv, _mul_vs, _mul_point_vv, _mul_point_vs,
          _div_vv, _div_vs, _div_sv, _square_v, _trig_v, _sin_values, _cos_values)


# commutative operations reuse the vs loop for sv with the operands swapped (the same
# corner set / the same sum: fl(a + b) = fl(b + a), fl(a b) = fl(b a))
_BINARY: dict[str, tuple[Any, Any, Any, bool]] = {
    "add": (_add_vv, _add_vs, None, True),
    "sub": (_sub_vv, _sub_vs, _sub_sv, False),
    "mul": (_mul_vv, _mul_vs, None, True),
    "div": (_div_vv, _div_vs, _div_sv, False),
}


# --------------------------------------------------------------------- threads
THREAD_MIN_SIZE = 1 << 18
"""Arrays below this many elements always run in the calling thread."""

_threads = int(os.environ["SMAP_KERNEL_THREADS"]) if os.environ.get("SMAP_KERNEL_THREADS", "").isdigit() else 1
_threads = max(1, _threads)
_pool: ThreadPoolExecutor | None = None
_pool_key = (-1, 0)  # (pid, workers) the pool was made for


def set_threads(n: int) -> None:
    """Run large kernels in ``n`` concurrent slices (``n >= 1``; default 1, or the
    environment variable ``SMAP_KERNEL_THREADS``)."""
    global _threads
    if int(n) < 1:
        raise SmapError(f"set_threads: expected n >= 1, got {n!r}")
    _threads = int(n)


def get_threads() -> int:
    """The number of slices large kernels run in (see ``set_threads``)."""
    return _threads


def _executor() -> ThreadPoolExecutor:
    global _pool, _pool_key
    key = (os.getpid(), max(1, _threads - 1))
    if _pool is None or _pool_key != key:
        # a pool inherited through fork has no threads in the child: make a new one
        if _pool is not None and _pool_key[0] == key[0]:
            _pool.shutdown(wait=False)
        _pool = ThreadPoolExecutor(max_workers=key[1], thread_name_prefix="smap-kernel")
        _pool_key = key
    return _pool


def _run(loop: Any, args: list[Any], n: int) -> tuple[Array, Array]:
    """``loop(*args, lo, hi)`` over ``n`` elements, in ``_threads`` slices when large.

    ``lo`` and ``hi`` are the two rows of one ``(2, n)`` allocation: one large block gets
    transparent huge pages where the system offers them (numpy advises them for large
    blocks), far fewer page faults than two separate arrays (measured: 14 instead of ~800
    per 1e6-element product on a fresh block).
    """
    buf = np.empty((2, n))
    lo = buf[0]
    hi = buf[1]
    t = _threads if n >= THREAD_MIN_SIZE else 1
    if t == 1:
        loop(*args, lo, hi)
        return lo, hi
    step = -(-n // t)
    step += -step % 64  # slices on cache-line multiples
    bounds = [(s, min(s + step, n)) for s in range(0, n, step)]

    def part(s: int, e: int) -> None:
        loop(*[a[s:e] if isinstance(a, np.ndarray) else a for a in args], lo[s:e], hi[s:e])

    pool = _executor()
    futures = [pool.submit(part, s, e) for s, e in bounds[1:]]
    part(*bounds[0])
    for f in futures:
        f.result()
    return lo, hi


# --------------------------------------------------------------------- entry points
def _operand(x: Any, shape: tuple[int, ...]) -> Any:
    """A flat contiguous view (``x`` has the result's shape), a float (one element), or None."""
    if isinstance(x, np.ndarray):
        if x.dtype != np.float64:
            return None
        if x.size == 1:
            return float(x.reshape(()))
        if x.shape == shape and x.flags.c_contiguous and x.flags.writeable:
            return x.reshape(-1)
        return None
    if isinstance(x, float):
        return x
    return None


def binary(op: str, alo: Any, ahi: Any, blo: Any, bhi: Any,
           shape: tuple[int, ...]) -> tuple[Array, Array] | None:
    """``[alo, ahi] op [blo, bhi]`` of shape ``shape``, or None if the operands do not fit.

    ``op`` in ``add``, ``sub``, ``mul``, ``div``; the numpy kernels are ``interval._add_k``,
    ``_sub_k``, ``_mul_k``, ``_div_k``.
    """
    a = (_operand(alo, shape), _operand(ahi, shape))
    b = (_operand(blo, shape), _operand(bhi, shape))
    if any(v is None for v in (*a, *b)):
        return None
    va, vb = isinstance(a[0], np.ndarray), isinstance(b[0], np.ndarray)
    if va != isinstance(a[1], np.ndarray) or vb != isinstance(b[1], np.ndarray) or not (va or vb):
        return None
    vv, vs, sv, commutative = _BINARY[op]
    if va and vb:
        loop, args = vv, [*a, *b]
    elif va:
        loop, args = vs, [*a, *b]
    elif commutative:
        loop, args = vs, [*b, *a]
    else:
        loop, args = sv, [*a, *b]
    n = math.prod(shape)
    lo, hi = _run(loop, args, n)
    return lo.reshape(shape), hi.reshape(shape)


def mul_point(alo: Any, ahi: Any, c: Any, shape: tuple[int, ...]) -> tuple[Array, Array] | None:
    """``[alo, ahi] * c`` for exact reals ``c`` (``interval._mul_point_k``), or None."""
    a = (_operand(alo, shape), _operand(ahi, shape))
    cc = _operand(c, shape)
    if any(v is None for v in (*a, cc)):
        return None
    if not isinstance(a[0], np.ndarray) or not isinstance(a[1], np.ndarray):
        # a scalar interval times an array: two of the four corners of ``_mul_k`` coincide
        return binary("mul", alo, ahi, c, c, shape)
    loop = _mul_point_vv if isinstance(cc, np.ndarray) else _mul_point_vs
    lo, hi = _run(loop, [*a, cc], math.prod(shape))
    return lo.reshape(shape), hi.reshape(shape)


def square(xlo: Any, xhi: Any, shape: tuple[int, ...]) -> tuple[Array, Array] | None:
    """``[mig^2, mag^2]`` rounded outward (``interval._square_k``), or None."""
    a = (_operand(xlo, shape), _operand(xhi, shape))
    if not all(isinstance(v, np.ndarray) for v in a):
        return None
    lo, hi = _run(_square_v, list(a), math.prod(shape))
    return lo.reshape(shape), hi.reshape(shape)


def trig(xlo: Any, xhi: Any, shift: float, shape: tuple[int, ...]) -> tuple[Array, Array] | None:
    """Range of ``cos(x - shift pi)`` (``interval._trig_k``: cos for 0, sin for 0.5), or None."""
    a = (_operand(xlo, shape), _operand(xhi, shape))
    if not all(isinstance(v, np.ndarray) for v in a):
        return None
    lo, hi = _run(_trig_v, [*a, float(shift)], math.prod(shape))
    return lo.reshape(shape), hi.reshape(shape)
