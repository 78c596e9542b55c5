"""Heuristic pruning (paper Section III-D): a point cloud near the singular set, and its use.

1. Point cloud (III-D.1): ``starts`` configurations are drawn uniformly in the search box
   and their manipulability ``m(q) = |det J*(q)|`` is computed; only the fraction ``keep``
   with the lowest ``m`` is kept (the paper's pre-filter by a manipulability threshold,
   so that each start converges to a *nearby* minimum and the cloud covers the whole
   singular set, not just its most attractive parts). Each kept start then descends
   ``m`` by gradient steps (eq. 17) with the exact gradient (forward-mode AD of the float
   kernel, ``smap_core.robot.det_gradient``) and the Polyak step ``alpha = m / |grad m|^2`` (the
   minimum value of ``m`` is 0, so this is Newton's step for ``det J* = 0`` along the
   gradient), halved until ``m`` decreases, projected on the search box; a point stops
   when an iteration no longer improves ``m`` by the relative amount ``rel_tol`` or after
   ``iterations`` steps. The points whose final ``m`` is below ``accept`` times the median
   manipulability of the starts form the cloud ``S_q``.
2. Use (III-D.2, in ``smap_core.engine.search``): a box whose searched volume is at most
   ``prune_volume`` and that contains a cloud point is declared singular (status 1,
   "heuristic") and stored without further bisection or certification.

Pruning only ever *adds* volume to the map: a pruned box is stored whole, in place of
the stored sub-boxes its subtree would have produced (which all lie inside it). Every
configuration outside a pruned map is outside the unpruned map, hence proven regular by
the same criteria. The free space stays proven free; what is lost is only tightness (and
a pruned box carries status 1, never "proven singular").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smap_core.errors import SmapError

_CHUNK = 4096


@dataclass(frozen=True)
class CloudOptions:
    """Parameters of the point cloud (paper III-D.1); the defaults suit the spatial scenarios."""

    starts: int = 100_000
    """Random configurations drawn in the search box."""
    keep: float = 0.1
    """Fraction of the starts (lowest manipulability) that is descended: the pre-filter."""
    iterations: int = 25
    """Most gradient steps per start."""
    rel_tol: float = 0.01
    """A point stops when a step improves ``m`` by less than this fraction."""
    accept: float = 1e-4
    """Final ``m`` must be below ``accept * median(m(starts))`` for a point to join the cloud."""
    seed: int = 0

    def __post_init__(self) -> None:
        if self.starts < 1:
            raise SmapError(f"prune starts must be at least 1, got {self.starts}")
        if not 0 < self.keep <= 1:
            raise SmapError(f"prune keep must be a fraction in (0, 1], got {self.keep}")
        if self.iterations < 0:
            raise SmapError(f"prune iterations must be >= 0, got {self.iterations}")
        if not (self.accept > 0 and self.rel_tol > 0):
            raise SmapError("prune accept and rel_tol must be positive")


def boxes_containing_points(lo: np.ndarray, hi: np.ndarray, cloud: np.ndarray, searched: np.ndarray) -> np.ndarray:
    """True where the closed box ``[lo, hi]`` contains a cloud point (searched coordinates only).

    ``lo, hi``: (B, n); ``cloud``: (P, n); ``searched``: (n,) bool. Returns (B,) bool.
    Vectorized: the cloud is sorted along the first searched axis, each box's candidate
    range on that axis is found by ``searchsorted``, and only those candidates are tested.
    """
    B = len(lo)
    out = np.zeros(B, dtype=bool)
    if B == 0 or len(cloud) == 0:
        return out
    axes = np.flatnonzero(searched)
    key = int(axes[np.argmax(np.ptp(cloud[:, axes], axis=0))]) if len(cloud) > 1 else int(axes[0])
    pts = _sorted_cloud(cloud, key)
    a = np.searchsorted(pts[:, key], lo[:, key], side="left")
    b = np.searchsorted(pts[:, key], hi[:, key], side="right")
    counts = b - a
    total = int(counts.sum())
    if total == 0:
        return out
    owner = np.repeat(np.arange(B), counts)
    offsets = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    cand = pts[np.repeat(a, counts) + offsets][:, axes]
    inside = np.all((cand >= lo[owner][:, axes]) & (cand <= hi[owner][:, axes]), axis=1)
    out[owner[inside]] = True
    return out


_SORT_CACHE: dict = {}


def _sorted_cloud(cloud: np.ndarray, key: int) -> np.ndarray:
    """The cloud sorted along ``key`` (cached per cloud array: the search calls this per batch)."""
    ident = (id(cloud), cloud.shape, key)
    hit = _SORT_CACHE.get(ident)
    if hit is not None and hit[0] is cloud:
        return hit[1]
    pts = cloud[np.argsort(cloud[:, key], kind="stable")]
    _SORT_CACHE.clear()
    _SORT_CACHE[ident] = (cloud, pts)
    return pts


def _det(model, q: np.ndarray) -> np.ndarray:
    from smap_core.robot import float_kernels

    return float_kernels.det_generalized_jacobian(model, q)


def _det_grad(model, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from smap_core.robot.det_gradient import det_and_gradient

    d, g = np.empty(len(q)), np.empty(q.shape)
    for s in range(0, len(q), _CHUNK):
        d[s : s + _CHUNK], g[s : s + _CHUNK] = det_and_gradient(model, q[s : s + _CHUNK])
    return d, g


@dataclass
class CloudResult:
    """The point cloud and how it was obtained."""

    points: np.ndarray
    """Near-singular configurations. Shape: (P, n)."""
    manipulability: np.ndarray
    """Their ``|det J*|``. Shape: (P,)."""
    threshold: float
    """The acceptance threshold on ``m``."""
    descended: int
    """Starts kept by the pre-filter and descended."""
    seconds: float


def point_cloud(robot, lower: np.ndarray, upper: np.ndarray, options: CloudOptions | None = None) -> CloudResult:
    """Near-singular configurations in the box ``[lower, upper]`` (n,) by descent of |det J*|.

    Deterministic for given options (seeded generator). Coordinates with ``lower == upper``
    stay at their value. See the module docstring for the method (paper III-D.1, eq. 17).
    """
    import time

    opt = options or CloudOptions()
    t0 = time.perf_counter()
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    model = robot.model
    rng = np.random.default_rng(opt.seed)
    q0 = rng.uniform(lower, upper, size=(opt.starts, len(lower)))
    m0 = np.abs(_det(model, q0))
    median = float(np.median(m0))
    threshold = opt.accept * median
    k = max(1, int(round(opt.keep * opt.starts)))
    q = q0[np.argsort(m0, kind="stable")[:k]]
    m = np.abs(_det(model, q))
    active = np.flatnonzero(m > threshold)
    for _ in range(opt.iterations):
        if not len(active):
            break
        qa = q[active]
        d, g = _det_grad(model, qa)
        ma = np.abs(d)
        g = np.sign(d)[:, None] * g  # gradient of m = |det J*|
        g2 = np.sum(g * g, axis=1)
        # Polyak step (min m = 0): Newton's step for det J* = 0 along the gradient.
        alpha = np.where(g2 > 0, ma / np.where(g2 > 0, g2, 1.0), 0.0)
        improved = np.zeros(len(active), dtype=bool)
        q_new, m_new = qa.copy(), ma.copy()
        step = alpha
        todo = np.arange(len(active))
        for _half in range(4):
            if not len(todo):
                break
            trial = np.clip(qa[todo] - step[todo, None] * g[todo], lower, upper)
            mt = np.abs(_det(model, trial))
            ok = mt < ma[todo] * (1.0 - opt.rel_tol)
            q_new[todo[ok]], m_new[todo[ok]] = trial[ok], mt[ok]
            improved[todo[ok]] = True
            todo = todo[~ok]
            step = 0.5 * step
        q[active], m[active] = q_new, m_new
        active = active[improved & (m_new > threshold)]
    sel = m <= threshold
    return CloudResult(points=q[sel], manipulability=m[sel], threshold=threshold, descended=k, seconds=time.perf_counter() - t0)


def prune_volume_for_levels(lower: np.ndarray, upper: np.ndarray, searched: np.ndarray, epsilon: float, levels: int) -> float:
    """Searched volume of the boxes ``levels`` bisections above the finest (``epsilon``) level.

    Bisection along the widest side makes every box of one depth the same shape, so the
    depth ``D`` at which boxes reach ``epsilon`` is one number; the threshold is the volume
    of a box of depth ``D - levels`` (with a relative slack of 1e-9 against rounding).
    """
    width = np.where(searched, np.asarray(upper, float) - np.asarray(lower, float), 0.0)
    depth = 0
    while np.max(width) > epsilon:
        i = int(np.argmax(width))
        width[i] *= 0.5
        depth += 1
    total = float(np.prod(np.where(searched, np.asarray(upper, float) - np.asarray(lower, float), 1.0)))
    return total / 2.0 ** max(0, depth - levels) * (1 + 1e-9)
