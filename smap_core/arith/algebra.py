"""Scalar-type dispatch: one robot code path for floats, intervals and Taylor models.

The robot kinematics and dynamics (``smap_core.robot.dynamics``) are written once, with
only ``+``, ``-``, ``*``, ``@``, unary minus, indexing (``x[..., i]``, ``x[..., None]``)
and the functions below.  Each function dispatches on the argument's type:

* ``numpy.ndarray`` / Python floats: numpy;
* ``smap_core.arith.interval.Interval`` and ``smap_core.arith.taylor.TaylorModel``: the type's
  own methods (``x.sin()``, ``x.cos()``, ``x.swapaxes(a, b)``) and its classmethods
  ``_stack(items, axis)`` / ``_concatenate(items, axis)``, which accept a mix of
  the type itself and plain float arrays (promoted to exact constants).

Nothing here rounds; rounding lives in ``smap_core.arith.rounding``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def _generic_type(items: Sequence[Any]) -> type | None:
    """The first non-numpy type among ``items`` (None when all are plain arrays)."""
    for item in items:
        if not isinstance(item, (np.ndarray, np.generic, float, int)):
            return type(item)
    return None


def sin(x: Any) -> Any:
    if isinstance(x, (np.ndarray, np.generic, float, int)):
        return np.sin(x)
    return x.sin()


def cos(x: Any) -> Any:
    if isinstance(x, (np.ndarray, np.generic, float, int)):
        return np.cos(x)
    return x.cos()


def swapaxes(x: Any, axis1: int, axis2: int) -> Any:
    if isinstance(x, np.ndarray):
        # A contiguous copy: numpy's matmul falls back to a slow loop on strided views.
        return np.ascontiguousarray(np.swapaxes(x, axis1, axis2))
    return x.swapaxes(axis1, axis2)


def transpose(x: Any) -> Any:
    """Swap the last two axes (a batched matrix transpose)."""
    return swapaxes(x, -1, -2)


def stack(items: Sequence[Any], axis: int = 0) -> Any:
    kind = _generic_type(items)
    if kind is None:
        return np.stack([np.asarray(i, dtype=float) for i in items], axis=axis)
    return kind._stack(list(items), axis)


def concatenate(items: Sequence[Any], axis: int = 0) -> Any:
    kind = _generic_type(items)
    if kind is None:
        return np.concatenate([np.asarray(i, dtype=float) for i in items], axis=axis)
    return kind._concatenate(list(items), axis)


def reciprocal(x: Any) -> Any:
    """``1 / x``; the generic types enclose it where ``x`` excludes 0 (see each type)."""
    if isinstance(x, (np.ndarray, np.generic, float, int)):
        return 1.0 / np.asarray(x, dtype=float)
    return x.reciprocal() if hasattr(x, "reciprocal") else 1.0 / x


def is_float(x: Any) -> bool:
    """True when ``x`` is a plain float array (the fast path may use numpy.linalg)."""
    return isinstance(x, (np.ndarray, np.generic, float, int))


def distinct_rows(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(first, inverse)`` for the rows of a float array ``a (K, m)``: the index of one
    occurrence of each distinct row (by bit pattern: ``-0.0`` and ``0.0`` differ), and for
    each row the position of its own in ``first``, so ``a[first][inverse] == a``.

    ``numpy.unique(a, axis=0)`` sorts rows as structured records, several times slower.
    """
    keys = np.ascontiguousarray(a, dtype=np.float64).view(np.int64)
    K = len(keys)
    if K == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order = np.lexsort(keys.T[::-1])
    s = keys[order]
    new = np.ones(K, dtype=bool)
    new[1:] = np.any(s[1:] != s[:-1], axis=1)
    inverse = np.empty(K, dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    return order[new], inverse
