"""Forward-mode automatic differentiation: a dual number with a vector of tangents.

``Dual(val, tan)`` holds a float value ``val`` of shape ``(*shape)`` and its derivatives
``tan`` of shape ``(K, *shape)`` along ``K`` seed directions (the tangent axis **first**,
like the monomial axis of a Taylor model). It implements the generic scalar contract of
docs/conventions.md (``+ - *``, unary ``-``, ``@``, indexing of the value axes, ``sin``,
``cos``, ``swapaxes``, ``_stack``, ``_concatenate``), so the generic dynamics
(``smap_core.robot.dynamics``) run on it unchanged and return exact derivatives (exact up to
float rounding: no truncation error, unlike finite differences).

``smap_core.robot.det_gradient`` uses it for ``det J*`` and its gradient; ``adjugate`` here
is the matrix part of Jacobi's formula ``d det J = tr(adj(J) dJ)``, accurate at and near
singular matrices, unlike ``det(J) tr(J^-1 dJ)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Dual:
    """A float array with its derivatives along ``K`` directions."""

    val: np.ndarray
    """The value. Shape: (*shape)."""
    tan: np.ndarray
    """The derivatives, tangent axis first. Shape: (K, *shape)."""

    __array_ufunc__ = None  # numpy defers to our reflected operators
    __array_priority__ = 1500

    # --- construction ---------------------------------------------------------------
    @classmethod
    def variables(cls, q: np.ndarray) -> Dual:
        """``q (*batch, n)`` seeded with the ``n`` unit directions: ``tan[k] = e_k``."""
        q = np.asarray(q, dtype=float)
        n = q.shape[-1]
        tan = np.zeros((n,) + q.shape)
        tan[np.arange(n), ..., np.arange(n)] = 1.0
        return cls(q, tan)

    @staticmethod
    def _lift(x: Any, K: int) -> Dual:
        if isinstance(x, Dual):
            return x
        v = np.asarray(x, dtype=float)
        return Dual(v, np.zeros((K,) + v.shape))

    @property
    def shape(self) -> tuple[int, ...]:
        return self.val.shape

    @property
    def ndim(self) -> int:
        return self.val.ndim

    @property
    def K(self) -> int:
        return self.tan.shape[0]

    def _t(self, ndim: int) -> np.ndarray:
        """``tan`` with singleton axes after the tangent axis, so its value part has ``ndim`` axes."""
        extra = ndim - self.val.ndim
        return self.tan.reshape((self.K,) + (1,) * extra + self.val.shape) if extra > 0 else self.tan

    # --- arithmetic -------------------------------------------------------------------
    def __add__(self, other: Any) -> Dual:
        if isinstance(other, Dual):
            v = self.val + other.val
            return Dual(v, self._t(v.ndim) + other._t(v.ndim))
        v = self.val + other
        return Dual(v, np.broadcast_to(self._t(v.ndim), (self.K,) + v.shape))

    __radd__ = __add__

    def __neg__(self) -> Dual:
        return Dual(-self.val, -self.tan)

    def __sub__(self, other: Any) -> Dual:
        return self + (-other)

    def __rsub__(self, other: Any) -> Dual:
        return (-self) + other

    def __mul__(self, other: Any) -> Dual:
        if isinstance(other, Dual):
            v = self.val * other.val
            return Dual(v, self._t(v.ndim) * other.val + self.val * other._t(v.ndim))
        o = np.asarray(other, dtype=float)
        v = self.val * o
        return Dual(v, self._t(v.ndim) * o)

    __rmul__ = __mul__

    def __matmul__(self, other: Any) -> Dual:
        if isinstance(other, Dual):
            v = self.val @ other.val
            return Dual(v, self._t(v.ndim) @ other.val + self.val @ other._t(v.ndim))
        o = np.asarray(other, dtype=float)
        v = self.val @ o
        return Dual(v, self._t(v.ndim) @ o)

    def __rmatmul__(self, other: Any) -> Dual:
        o = np.asarray(other, dtype=float)
        v = o @ self.val
        return Dual(v, o @ self._t(v.ndim))

    def sin(self) -> Dual:
        return Dual(np.sin(self.val), self.tan * np.cos(self.val))

    def cos(self) -> Dual:
        return Dual(np.cos(self.val), -self.tan * np.sin(self.val))

    # --- shape ------------------------------------------------------------------------
    def __getitem__(self, index: Any) -> Dual:
        index = index if isinstance(index, tuple) else (index,)
        return Dual(self.val[index], self.tan[(slice(None),) + index])

    def swapaxes(self, axis1: int, axis2: int) -> Dual:
        a1 = axis1 if axis1 < 0 else axis1 + 1
        a2 = axis2 if axis2 < 0 else axis2 + 1
        return Dual(np.swapaxes(self.val, axis1, axis2), np.swapaxes(self.tan, a1, a2))

    @classmethod
    def _items(cls, items: Sequence[Any]) -> list[Dual]:
        K = next(i.K for i in items if isinstance(i, Dual))
        return [cls._lift(i, K) for i in items]

    @classmethod
    def _stack(cls, items: Sequence[Any], axis: int = 0) -> Dual:
        duals = cls._items(items)
        shape = np.broadcast_shapes(*(d.shape for d in duals))
        vals = [np.broadcast_to(d.val, shape) for d in duals]
        tans = [np.broadcast_to(d.tan, (d.K,) + shape) for d in duals]
        t_axis = axis if axis < 0 else axis + 1
        return Dual(np.stack(vals, axis=axis), np.stack(tans, axis=t_axis))

    @classmethod
    def _concatenate(cls, items: Sequence[Any], axis: int = 0) -> Dual:
        duals = cls._items(items)
        t_axis = axis if axis < 0 else axis + 1
        return Dual(np.concatenate([d.val for d in duals], axis=axis), np.concatenate([d.tan for d in duals], axis=t_axis))


def adjugate(A: np.ndarray) -> np.ndarray:
    """``adj(A) = det(A) A^-1``, by the SVD so that it stays accurate where ``A`` is singular.

    ``A = U S V^T`` gives ``adj(A) = det(U) det(V) V diag(prod_{j != i} s_j) U^T``.
    Shape: (*batch, d, d) -> (*batch, d, d).
    """
    U, S, Vt = np.linalg.svd(A)
    d = S.shape[-1]
    others = np.stack([np.prod(np.delete(S, i, axis=-1), axis=-1) for i in range(d)], axis=-1)
    sign = np.linalg.det(U) * np.linalg.det(Vt)
    return sign[..., None, None] * (np.swapaxes(Vt, -1, -2) * others[..., None, :]) @ np.swapaxes(U, -1, -2)
