"""Certificates on batches of boxes: "proven free of singularities" or "not proven".

Every criterion maps a batch of boxes ``lo, hi`` of shape ``(B, n)`` (coordinates that
are held, or the unsearched last joint, have ``lo == hi``) to a bool array ``(B,)``.
``True`` is a proof, floating-point rounding included, that ``det J*`` has no zero in
the box; ``False`` only means the test failed.

* ``ia`` — paper's criterion 1: interval ``J*`` by eq. (14) (interval ``J_m, J_b, M_b,
  M_bm``, verified enclosure of ``M_b^-1``) and the Rex-Rohn test (eq. 15). The interval
  matrices come from the generic ``dynamics.system_matrices``, recorded once and replayed
  compiled (``smap_core.robot.interval_tape``).
* ``tm`` — paper's criterion 2: order-3 Taylor model of ``det M_em`` (inverse chain,
  eq. 11, 13, 16); regular when 0 is not in its bound.
* ``cf`` — ours: a first-order Taylor model (a centered form with a rigorous remainder)
  of ``A = [[M_b, M_bm], [J_b, J_m]]``, whose determinant is ``det M_b det J*`` with
  ``det M_b > 0`` (Schur complement), preconditioned by ``C ~ A(c)^-1`` at the box
  centre: ``A`` is regular on the box if ``rho(mag(I - C A)) < 1`` (Neumaier 1990,
  Sec. 4.1; Rex & Rohn 1998, Thm. 3.1). The linear part of ``C A`` keeps the dependency
  between entries and needs no matrix inverse inside the box, so its over-estimation
  shrinks linearly with the box.
* ``pa1``, ``pa2``, ``pa3`` — ours: a Taylor model of order 1, 2 or 3 of
  ``A``, preconditioned on both sides by the SVD of its value at the box centre,
  ``X = S^-1 U^T A V`` (so ``X(c) ~ I`` and the near-singular direction sits in one row),
  then Gaussian elimination on ``X`` in Taylor-model arithmetic: if every pivot's bound
  excludes 0, ``det X = prod(pivots) != 0`` on the whole box, hence ``det A != 0`` and
  ``det J* != 0`` (``det X = det(S^-1 U^T) det A det V`` with float, nonsingular factors).
  Unlike the matrix tests (``ia``, ``cf``), whose sufficient condition bounds every
  perturbation direction at once, this bounds the determinant itself, and unlike
  ``tm`` it avoids the cancellation of a Laplace expansion of a badly scaled matrix:
  near a singular sheet ``J*`` has one small singular value, and the preconditioning
  confines the large relative variation to the last row, which enters the pivots
  linearly.

* ``pcs3r`` — ours, the whole robot's (scenario ``spatial6-full``): ``pcs3`` with ``J*`` in
  the frame of body 2 in its ``pj`` tests (``pa2``, on ``A``, keeps the spacecraft's
  frame), without ``pj2`` (in that frame it proves none of the boxes ``pj3`` fails),
  ``pj3`` alone on the boxes wider than epsilon (in that frame it proves boxes up
  to 0.375 rad wide far from the sheets, so the scenario tries it up to 0.38 rad), and its
  subdivision cut by sensitivity (:func:`subdivided`, ``axis="sensitive"``), and a test
  spent above epsilon only where the box's :func:`reach` (how far the float ``det J*``'s
  linear model stays from zero) makes a proof likely (``pcs(..., by_reach=True)``): the
  whole robot's map in about 12 minutes on 2 cores instead of 66 min for ``pcs3``, 18.94 %
  of the joint space instead of 19.09 % (benchmarks/RESULTS.md).
* ``pj2r``, ``pc2r`` (the default) — ours: ``pj2`` with ``J*`` in the frame of body 2, and
  ``pc2r`` then ``pa2`` where it fails (a planar chain keeps the spacecraft's frame, so
  there ``pc2r`` is ``pc2``). The spatial6 scenarios take ``pj2r``: on the 72,451 boxes the
  ``pc2`` search of spatial6 tries it proves 95.0 % (every box ``pc2`` proves, 91.0 %, and
  more) at about 0.65 of ``pc2``'s CPU, and ``pa2`` proves none of the boxes it fails.
* ``pr2r`` (the default for a redundant arm), ``pr3r`` — ours: ``pr2`` / ``pr3`` with ``J*``
  in the frame of body 2 (``dynamics.rooted_kinematics``: the twists of ``S`` rotated by
  that body's orientation, the same determinant and rank, every body at most four joint
  rotations away instead of six), whose Taylor models carry less remainder: on the whole 7-DOF Panda's finest cells
  at epsilon 0.2 ``pr3r`` proves 84-87 % where ``pr3`` proves 66-69 %, and 82 % of the cells
  with two sides doubled where ``pr3`` proves 1 % (``benchmarks/bench_spatial7_full.py``);
  the on-demand proofs take ``J*`` in that frame too (``smap_core.certify``).

* ``pcs2`` — ours: ``pc2``, then, on the boxes it fails and the search would store (those
  at epsilon), ``pj2`` on a local subdivision of the box (:func:`subdivided`: up to
  ``SUBDIVISION_DEPTH`` bisections, given up at the first float sign change): it proves
  boxes below the map's resolution without storing finer boxes, and its map is contained
  in ``pc2``'s.
* ``pcs3`` — ours: ``pj2``, then order 3 (``pj3``) where it fails, then
  on the boxes still open that the search would store, ``pj3`` on a local subdivision, and
  ``pa2`` on what is left (:func:`pcs3`): about twice ``pc2``'s time for a third of its map.

Speed: ``pa1..3``, ``pj1..3`` and ``pr1..3`` run compiled (``COMPILED``; ``SMAP_COMPILED=0``
selects the numpy ``TaylorModel`` path, the reference): the matrix is the generic
``dynamics.a_matrix`` / ``generalized_jacobian`` recorded once per model and replayed on
scalar Taylor models box by box (``smap_core.robot.tm_tape``), then the SVD factors at the
centre (numpy) and the preconditioned elimination in one compiled loop
(``smap_core.arith.tm_kernels``). Both paths are enclosures with the same formulas up to
where rounding errors are bounded; on the benchmark scenarios they give the same verdicts
and the same maps (``tests/arith/test_tm_kernels.py``).

The search runs the float probes and the proofs of singularity (``smap_core.engine.probes``)
beside these certificates.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np

from smap_core.arith import svd_kernels, tm_kernels
from smap_core.robot import dynamics, float_kernels, interval_tape, tm_tape
from smap_core.arith.interval import Interval
from smap_core.engine.boxes import corner_points, var_axes as _var_axes
from smap_core.engine.criterion_names import DEFAULT_CRITERION, DEFAULT_RANK_CRITERION, NAMES
from smap_core.engine.probes import CORNER_MAX_AXES, sample_points
from smap_core.errors import SmapError
from smap_core.robot.model import ChainModel
from smap_core.arith.regularity import approximate_inverse, full_rank, rex_rohn_regular, spectral_radius_upper, verified_inverse
from smap_core.arith.taylor import TMSpace, variables
from smap_core.arith.taylor_space import ball_weights

CriterionName = Literal["ia", "tm", "cf", "pa1", "pa2", "pa3", "pj1", "pj2", "pj3", "pj2r", "pc2", "pc2r", "pcs2", "pcs3", "pcs3r",
                        "pr1", "pr2", "pr3", "pr2r", "pr3r", "fr"]


def _interval_jstar(model: ChainModel, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, Interval]:
    """Interval J* of eq. 14 on the boxes (verified enclosure of ``M_b^-1``) and where that
    enclosure exists: ``(ok (B,), J*)``."""
    sm = interval_tape.system_matrices(model, Interval(lo, hi))  # dynamics.system_matrices, replayed compiled
    inv = verified_inverse(sm.M_b)
    ok = inv.regular
    Minv = Interval._make(np.where(ok[:, None, None], inv.inverse.lo, 0.0), np.where(ok[:, None, None], inv.inverse.hi, 0.0))
    return ok, sm.J_m - (sm.J_b @ Minv) @ sm.M_bm


def ia(model: ChainModel, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Paper's criterion 1 (eq. 14-15) on interval J*."""
    ok, J_star = _interval_jstar(model, lo, hi)
    return ok & rex_rohn_regular(J_star)


def tm(model: ChainModel, lo: np.ndarray, hi: np.ndarray, *, order: int = 3) -> np.ndarray:
    """Paper's criterion 2 (eq. 16): 0 not in the bound of the order-3 Taylor model of det M_em."""
    axes = _var_axes(lo, hi)
    Q = variables(TMSpace(len(axes), order), lo, hi, var_axes=axes)
    _, M_em = dynamics.inverse_chain_matrices(model, Q)
    bound = M_em.det().bound()
    return (bound.lo > 0) | (bound.hi < 0)


def _first_order_precond(T) -> np.ndarray:
    """``rho(mag(I - C T)) < 1`` with ``C`` the float inverse of ``T``'s constant part."""
    C = approximate_inverse(T.coeffs[0])
    good = np.all(np.isfinite(C), axis=(-2, -1))
    C = np.where(good[..., None, None], C, 0.0)
    X = (C @ T).bound()
    d = X.shape[-1]
    G = (np.eye(d) - X).mag()
    return good & (spectral_radius_upper(G) < 1.0)


def cf(model: ChainModel, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Ours: first-order Taylor model of A = [[M_b, M_bm], [J_b, J_m]], preconditioned test."""
    axes = _var_axes(lo, hi)
    Q = variables(TMSpace(len(axes), 1), lo, hi, var_axes=axes)
    return _first_order_precond(dynamics.a_matrix(model, Q))


def _svd_preconditioned(T):
    """``S^-1 U^T T V_m`` with ``T(c) = U S V^T`` at the constant part (float factors,
    rigorous product); ``V_m`` the first ``m`` right singular vectors, so the result is
    ``m x m`` for a ``m x n`` (``n >= m``) ``T``."""
    P, Q, good = _svd_factors(T.coeffs[0])
    return (P @ T) @ Q, good


def _pivots_exclude_zero(X) -> np.ndarray:
    """Gaussian elimination without pivoting in Taylor-model arithmetic; True where every pivot != 0."""
    ok = np.ones(X.shape[0], dtype=bool)
    d = X.shape[-1]
    for k in range(d):
        pivot = X[:, 0, 0]
        b = pivot.bound()
        ok &= (b.lo > 0) | (b.hi < 0)
        if k == d - 1:
            break
        factor = X[:, 1:, 0] * pivot.reciprocal()[:, None]
        X = X[:, 1:, 1:] - factor[:, :, None] * X[:, None, 0, 1:]
    return ok


def _svd_factors(A0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``P = S^-1 U^T (m, m)``, ``Q = V[:, :m] (n, m)`` of ``A0 = U S V^T`` (float,
    ``A0`` of shape ``(B, m, n)``, ``n >= m``), and where they are usable. For a square
    ``A0`` ``Q = V``; for a wide one ``Q`` spans the row space of ``A0`` (``A0 Q = U S``).
    The compiled Jacobi SVD (``smap_core.arith.svd_kernels``: LAPACK's factors to
    rounding, two to four times as fast on these sizes)."""
    return svd_kernels.svd_factors(A0)


def pivot_bounds_compiled(model: ChainModel, lo: np.ndarray, hi: np.ndarray, *, order: int = 2,
                          matrix: Literal["A", "J"] = "A", ball: bool = False,
                          root: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``pa``'s (``matrix="A"``) or ``pj``'s (``"J"``) pivots by the compiled kernels:
    ``(lo, hi)`` of shape ``(B, d)`` and ``good (B,)``.

    The matrix from the recorded generic ``dynamics.a_matrix`` / ``generalized_jacobian``
    replayed on Taylor models (``smap_core.robot.tm_tape``), the SVD factors at the centre
    in numpy, then the preconditioning and the elimination in one compiled loop over the
    boxes (``smap_core.arith.tm_kernels.precondition_eliminate``). After the first pivot
    whose bound contains 0 the others are ``[-inf, inf]``. ``ball``: the bounds hold on
    the ellipsoid inscribed in each box (the unit ball of the normalized variables, a ball
    for a cube) instead of the whole box, and are never wider (:func:`ball_free`).
    ``root`` (``matrix="J"``): ``J*`` with its twists in the frame of that body
    (``dynamics.rooted_kinematics``: the same determinant and rank, less remainder).
    """
    axes = _var_axes(lo, hi)
    space = TMSpace(len(axes), order)
    if matrix == "A":
        coef, rlo, rhi = tm_tape.a_matrix(model, space, lo, hi, axes)
    else:
        coef, rlo, rhi = tm_tape.generalized_jacobian(model, space, lo, hi, axes, root=root)
    B, d, e = coef.shape[:3]
    P, Q, good = _svd_factors(coef[..., 0])
    plo, phi = np.empty((B, d)), np.empty((B, d))
    tm_kernels.precondition_eliminate(coef, rlo, rhi, P, Q, space.nvars, order, *tm_kernels.tables(space),
                                      np.ascontiguousarray(space.power_index[:, min(order, 2)]),
                                      tm_tape.kernel_constants(space, max(d, e)), plo, phi,
                                      ball_weights(space) if ball else _NO_BALL)
    return plo, phi, good


_NO_BALL = np.empty(0)
"""The elimination's ball weights when the pivots are bounded over the whole box."""


def ball_free(model: ChainModel, lo: np.ndarray, hi: np.ndarray, *, order: int = 3,
              matrix: Literal["A", "J"] = "J", root: int = 0) -> np.ndarray:
    """True where ``rank J* = m`` (``det != 0`` for a square ``J*``) is proven on the
    ellipsoid inscribed in the box, ``{q : sum_j ((q_j - c_j) / r_j)^2 <= 1}`` over the
    box's varying coordinates (``c``, ``r`` the exact centre and half-widths): ``pj`` /
    ``pr`` (``matrix="J"``) or ``pa`` (``"A"``) with every pivot bounded over that
    ellipsoid (``tm_kernels._bound_ball``: the linear part by its Euclidean norm, not by the
    sum of its magnitudes). For a cube it is the ball of radius ``r`` around ``c``, which
    ``smap_core.certify`` proves around a configuration. Compiled path only. Shape: (B,)."""
    axes = _var_axes(lo, hi)
    if not len(lo):
        return np.zeros(0, dtype=bool)
    if not axes:  # point boxes: the ball is the point
        return pr(model, lo, hi, order=order, root=root) if matrix == "J" else pa(model, lo, hi, order=order)
    plo, phi, good = pivot_bounds_compiled(model, lo, hi, order=order, matrix=matrix, ball=True, root=root)
    return good & np.all((plo > 0) | (phi < 0), axis=1)


COMPILED = __import__("os").environ.get("SMAP_COMPILED", "1") != "0"
"""Whether ``pa``/``pj``/``pr`` of order 1 to 3 run the compiled kernels (``SMAP_COMPILED=0``: the numpy path)."""


def pa(model: ChainModel, lo: np.ndarray, hi: np.ndarray, *, order: int = 2) -> np.ndarray:
    """Ours: SVD-preconditioned Taylor model of A, Gaussian-elimination pivots exclude 0."""
    axes = _var_axes(lo, hi)
    if COMPILED and order <= 3 and axes and len(lo):
        plo, phi, good = pivot_bounds_compiled(model, lo, hi, order=order)
        return good & np.all((plo > 0) | (phi < 0), axis=1)
    Q = variables(TMSpace(len(axes), order), lo, hi, var_axes=axes)
    X, good = _svd_preconditioned(dynamics.a_matrix(model, Q))
    return good & _pivots_exclude_zero(X)


def pr(model: ChainModel, lo: np.ndarray, hi: np.ndarray, *, order: int = 2, root: int = 0) -> np.ndarray:
    """Ours, the rank test of a redundant arm: ``rank J* = m`` on the whole box.

    ``J*`` is ``m x n`` (``n >= m``). At the box centre ``J*(c) = U S V^T`` (float); with
    ``P = S^-1 U^T`` (``m x m``) and ``Q = V[:, :m]`` (``n x m``, the row space of
    ``J*(c)``), ``X(q) = P J*(q) Q`` is an ``m x m`` Taylor model with ``X(c) ~ I``. If the
    Gaussian-elimination pivots of ``X`` in Taylor-model arithmetic all exclude 0 (as
    ``pj``), ``det X != 0`` on the box, and ``m = rank X <= rank J*(q)`` for every ``q``
    in it. Any float ``P``, ``Q`` keep the proof valid; the SVD only makes it tight. On a
    square ``J*`` this is ``pj``. ``root``: ``J*`` in the frame of that body
    (``dynamics.rooted_kinematics``; the engine's criteria use 0, the spacecraft's).
    """
    axes = _var_axes(lo, hi)
    if COMPILED and order <= 3 and axes and len(lo):
        plo, phi, good = pivot_bounds_compiled(model, lo, hi, order=order, matrix="J", root=root)
        return good & np.all((plo > 0) | (phi < 0), axis=1)
    Q = variables(TMSpace(len(axes), order), lo, hi, var_axes=axes)
    X, good = _svd_preconditioned(dynamics.generalized_jacobian(model, Q, root=root))
    return good & _pivots_exclude_zero(X)


ROOT = 2
"""The body whose frame ``pr2r``, ``pr3r``, ``pcs3r`` and the on-demand proofs
(``smap_core.certify``) express ``J*`` in (``dynamics.rooted_kinematics``: the same
determinant and rank, every body at most four joint rotations away instead of six): on
spatial6 and spatial7 ``pj3`` / ``pr2`` then prove cubes around a configuration about 1.3
times as wide (median of 16 uniform configurations, the largest proven by bisection; 1.23
with the root at body 1, 1.02 at body 3, 0.85 at body 4), at the same cost."""


def rooted(model: ChainModel) -> int:
    """``ROOT`` for a spatial chain (at most its last body), 0 (the spacecraft) for a planar one."""
    return min(ROOT, model.n) if model.motion == "spatial" else 0


def fr(model: ChainModel, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Shary's full-rank test (ref. [36] of the paper) on interval ``J*`` (``m x n``, ``n >= m``).

    The interval ``J*`` as in ``ia`` (eq. 14: interval ``J_m, J_b, M_b, M_bm``, verified
    enclosure of ``M_b^-1``), then ``smap_core.arith.regularity.full_rank``: with
    ``R ~ mid(J*)^+`` (``n x m``), ``rho(mag(I - J* R)) < 1`` proves every member of rank
    ``m``. On a square ``J*`` it is the preconditioned regularity test.
    """
    ok, J_star = _interval_jstar(model, lo, hi)
    return ok & full_rank(J_star)


def pj(model: ChainModel, lo: np.ndarray, hi: np.ndarray, *, order: int = 2, root: int = 0) -> np.ndarray:
    """Ours: like ``pa`` on the Taylor model of J* itself (closed-form ``M_b^-1``, 6x6 pivots):
    ``pr`` on a square J* (``root``: J* in the frame of that body)."""
    return pr(model, lo, hi, order=order, root=root)


def pc(model: ChainModel, lo: np.ndarray, hi: np.ndarray, *, order: int = 2, root: int = 0) -> np.ndarray:
    """Ours (``pc2``; with ``root``, ``pc2r``, the default): the cascade ``pj`` then ``pa``,
    the second only where the first fails.

    A box is free when either proves it (each is sound alone), so the map is contained in
    ``pa``'s: never larger. ``root``: ``pj`` on ``J*`` in the frame of that body. ``pj``
    eliminates the 6x6 J* instead of ``pa``'s 12x12 A and costs about half as much; on the
    boxes the spatial6 and planar3 searches give the criterion it proves nearly all that
    ``pa`` proves (spatial6: 68 % against 73 %, planar3: 98.0 % against 98.1 %; none that
    ``pa`` fails), so ``pa`` runs on few boxes.
    """
    ok = pj(model, lo, hi, order=order, root=root)
    rest = np.flatnonzero(~ok)
    if rest.size:
        ok[rest] = pa(model, lo[rest], hi[rest], order=order)
    return ok


SUBDIVISION_DEPTH = 7
"""Bisections below a box that ``pcs2`` tries (at most ``2^7`` sub-boxes; in 5 searched
coordinates each side is halved once or twice). Measured on 3,000 epsilon-wide boxes drawn
by volume from the stored boxes of ``data/spatial6-full.h5`` (``benchmarks/bench_subdivision.py``):
depth 3, 5, 7, 9 prove 47 %, 62 %, 67 %, 68 % of their volume (pc2: none; a float sign
change is seen in 30 %), at 2.9, 5.2, 6.5 and 8.3 times ``pc2``'s CPU time on those boxes."""


def _bisect_widest(lo: np.ndarray, hi: np.ndarray, axes: np.ndarray, score: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Halve every box along its widest side among ``axes`` (or, given ``score (B, len(axes))``,
    its side of the largest score): box ``i`` -> ``2i``, ``2i + 1``."""
    rows = np.arange(len(lo))
    axis = axes[np.argmax((hi - lo)[:, axes] if score is None else score, axis=1)]
    mid = 0.5 * (lo[rows, axis] + hi[rows, axis])
    lo2, hi2 = np.repeat(lo, 2, axis=0), np.repeat(hi, 2, axis=0)
    hi2[2 * rows, axis] = mid
    lo2[2 * rows + 1, axis] = mid
    return lo2, hi2


def _sensitivity(lo: np.ndarray, hi: np.ndarray, axes: np.ndarray, det: np.ndarray) -> np.ndarray:
    """Per box and coordinate of ``axes``: ``|det(c + r_i e_i) - det(c - r_i e_i)| w_i``, the
    box's first-order variation of the float ``det J*`` along that side (from its
    ``probes.sample_points`` values ``det (B, S)``: face centres, or the mean over the corner
    pairs of a box sampled at its corners) times the side's width, which weighs the
    higher-order terms that halving it also cuts. Shape: (B, len(axes))."""
    v = len(axes)
    if v <= CORNER_MAX_AXES:  # centre, then the 2^v corners (bit b: hi on axes[b])
        corner = np.arange(2**v)
        var = np.stack([np.mean(np.abs(det[:, 1:][:, corner[(corner >> b & 1) == 1]] - det[:, 1:][:, corner[(corner >> b & 1) == 0]]), axis=1)
                        for b in range(v)], axis=1)
    else:  # centre, then per axis the face centres at -r and +r
        var = np.abs(det[:, 2::2] - det[:, 1::2])
    return var * (hi - lo)[:, axes]


REACH_FINEST = 1.03
"""``pcs3r``: an epsilon-wide box whose :func:`reach` is below this goes to the local
subdivision first, and gets its own test only where the subdivision fails (the same
verdicts in the other order: on the whole robot's epsilon-wide boxes the own test fails
about four in five of these, and the subdivision proves most of them)."""
REACH_RADIUS = 0.14
"""[rad] ``pcs3r`` tries a box wider than epsilon only where its :func:`reach` is at least
``1 + REACH_SLOPE * (rho - REACH_RADIUS)``, ``rho`` its half-diagonal: an order-3 model's
remainder grows with the box, so a wider box needs more room between ``det J*`` and its
zero. On the whole robot's attempts the test proves about half of the boxes at that
threshold and fewer below it (level by level: 0.202 rad half-diagonal, a reach of 1.1-1.2,
35 %; 0.356 rad, 1.35-1.5, 23 %; benchmarks/RESULTS.md)."""
REACH_SLOPE = 2.0
"""[1/rad] See :data:`REACH_RADIUS`."""


def reach(det: np.ndarray, v: int) -> np.ndarray:
    """``|det(c)| / sum_i |det(c + r_i e_i) - det(c - r_i e_i)| / 2`` per box, from the float
    ``det J*`` at its ``probes.sample_points`` (``det (B, 1 + 2 v)``: centre and face
    centres, ``v`` varying coordinates): how far the box's linear model of ``det J*`` stays
    from zero, in units of the box (below 1 it has a zero at the corner the face centres
    point to). ``inf`` where the samples are corners (``v <= CORNER_MAX_AXES``), NaN where
    a sample is. Shape: (B,)."""
    if v <= CORNER_MAX_AXES:
        return np.full(len(det), np.inf)
    lin = 0.5 * np.abs(det[:, 2::2] - det[:, 1::2]).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.abs(det[:, 0]) / lin


def subdivided(model: ChainModel, lo: np.ndarray, hi: np.ndarray, test: Callable[[ChainModel, np.ndarray, np.ndarray], np.ndarray],
               *, depth: int = SUBDIVISION_DEPTH, axis: Literal["widest", "sensitive"] = "widest",
               samples: np.ndarray | None = None, corner_change: np.ndarray | None = None) -> np.ndarray:
    """True where every sub-box of a local subdivision of the box is proven by ``test``.

    The boxes are bisected, level by level, down to ``depth`` bisections, along their
    widest varying side (``axis="widest"``) or along the side of the largest
    :func:`_sensitivity` (``"sensitive"``: the side across which the float ``det J*``
    varies most, where halving cuts most of what the certificate must bound; on the whole
    robot's boxes it proves more of them with about 40 % fewer tests); at each level ``test``
    runs on the sub-boxes not yet proven, and
    a box is proven when every leaf of its subdivision tree is (the union of the sub-boxes
    is the box, so ``det J* != 0`` on each of them is ``det J* != 0`` on the box: the proof
    rests on ``test`` alone). A box is given up as soon as the float ``det J*`` changes sign
    among the sample points of one of its sub-boxes (``probes.sample_points``: a zero of
    ``det J*`` inside, so no subdivision can succeed), or when a sub-box at the last level
    fails; with ``"sensitive"`` also, before the first cut, when it changes sign among the
    box's corners. ``samples`` (B, S): the float ``det J*`` at each box's
    ``probes.sample_points`` where the caller has them (``"sensitive"``; the same bits as
    computed here). ``corner_change`` (B,) bool, where given (``"sensitive"``): set where the
    box was given up at a sign change among its corners. The float values only decide where
    to cut and where to stop trying, never what is proven. Shape: (B,).
    """
    B = len(lo)
    alive = np.ones(B, dtype=bool)
    axes = np.asarray(_var_axes(lo, hi), dtype=np.int64)
    if B == 0 or axes.size == 0 or depth < 1:
        return np.zeros(B, dtype=bool)
    owner = np.arange(B)

    def dets(pts: np.ndarray) -> np.ndarray:  # float det J* at points (B, S, n): (B, S)
        return float_kernels.det_generalized_jacobian(model, pts.reshape(-1, pts.shape[-1])).reshape(pts.shape[:2])

    def changes(d: np.ndarray) -> np.ndarray:
        return (d.max(axis=1) > 0) & (d.min(axis=1) < 0)

    sensitive = axis == "sensitive"
    det = None
    if sensitive:
        # A float sign change at the corners: a zero of det J* inside (no subdivision can
        # prove the box), seen at 2^v evaluations before any test is spent on its sub-boxes.
        alive &= ~changes(dets(corner_points(lo, hi, list(axes))))
        if corner_change is not None:
            corner_change[:] = ~alive
        lo, hi, owner = lo[alive], hi[alive], owner[alive]
        if not len(lo):
            return alive
        det = dets(sample_points(lo, hi)) if samples is None else samples[alive]
    for level in range(1, depth + 1):
        lo, hi = _bisect_widest(lo, hi, axes, _sensitivity(lo, hi, axes, det) if sensitive else None)
        owner = np.repeat(owner, 2)
        det = dets(sample_points(lo, hi))
        alive[owner[changes(det)]] = False
        keep = alive[owner]
        lo, hi, owner, det = lo[keep], hi[keep], owner[keep], det[keep]
        if not len(lo):
            break
        failed = ~test(model, lo, hi)
        if level == depth:
            alive[owner[failed]] = False
            break
        lo, hi, owner, det = lo[failed], hi[failed], owner[failed], det[failed]
        keep = alive[owner]  # a box with a failed sibling at this level is still open
        lo, hi, owner, det = lo[keep], hi[keep], owner[keep], det[keep]
        if not len(lo):
            break
    return alive


def pcs(model: ChainModel, lo: np.ndarray, hi: np.ndarray, *, order: int = 2, final: np.ndarray | None = None,
        depth: int = SUBDIVISION_DEPTH, strong: int | None = None, root: int = 0,
        strong_only: bool = False, axis: Literal["widest", "sensitive"] = "widest", by_reach: bool = False,
        samples: np.ndarray | None = None) -> np.ndarray:
    """Ours: ``pc`` and, where it fails, ``pj`` on a local subdivision of the box (:func:`subdivided`).

    A cascade by width: the cheap test first, the stronger one only on the boxes it fails,
    and (with ``final``, a bool array ``(B,)``: the boxes the search stores when they are
    not proven, those at epsilon) only on the boxes that would otherwise stay in the map;
    a wider box is bisected by the search anyway. Without ``final`` every box that ``pc``
    fails is subdivided. A box ``pc`` proves is proven here, so the map is contained in
    ``pc``'s: never larger. This proves boxes below the map's resolution ``epsilon``
    without storing the finer boxes: the map keeps epsilon-wide boxes, only fewer.
    ``strong`` (an order, or None): ``pj`` of that order on the boxes ``pj`` fails, and as
    the subdivision's test (``pcs3``). ``strong_only`` (with ``final`` and ``strong``):
    ``pj`` of order ``strong`` alone, without the cheap ``pj`` before it (``pcs3r``: in
    the frame of body 2 ``pj2`` proves none of the boxes ``pj3`` fails, measured on the
    whole robot's boxes: above epsilon it proves almost none, at epsilon a third where
    ``pj3`` proves three in four), then on the boxes at epsilon it fails the subdivision
    and ``pa`` as below; the boxes above epsilon get ``pj`` of order ``strong`` only.
    ``axis``: how the subdivision cuts (:func:`subdivided`).

    ``by_reach`` (with ``strong_only``, ``final`` and face-centre samples; ``pcs3r``): a test
    is spent only where it is likely to prove, judged by the box's :func:`reach`: a box
    above epsilon below ``1 + REACH_SLOPE * (rho - REACH_RADIUS)`` is not tried (the search
    bisects it), a box at epsilon below ``REACH_FINEST`` gets its own test after the
    subdivision, only where that fails, and ``pa`` is not run on a box whose float ``det J*``
    changes sign among its corners (a zero inside: on the whole robot 60 % of the boxes
    that reach ``pa``, which proves none of them; the same verdicts at epsilon). Nothing is proven by
    the float values: a box is free only where a test proved it (or all of its sub-boxes).
    ``samples`` (B, 1 + 2 v): the float ``det J*`` at each box's ``probes.sample_points``
    where the caller has them (the search's pre-pass); computed here otherwise (the same
    bits: the float kernel gives a configuration's value in any batch).
    """
    # pc's two tests and the subdivision in the order that costs least, the same verdicts:
    # pj; (pj of order ``strong`` where it fails;) on the boxes to subdivide, the subdivision,
    # then pa on what it leaves (pa proves almost none of the boxes the subdivision fails,
    # and few of those pj fails); pa on the others. With ``strong_only``: pj of order
    # ``strong`` first, and pa on the boxes at epsilon only.
    alone = strong_only and final is not None and strong is not None
    v = len(_var_axes(lo, hi)) if len(lo) else 0
    by_reach = by_reach and alone and axis == "sensitive" and v > CORNER_MAX_AXES
    if by_reach:
        missing = np.arange(len(lo)) if samples is None else np.flatnonzero(~np.all(np.isfinite(samples), axis=1))
        if missing.size:
            samples = np.empty((len(lo), 1 + 2 * v)) if samples is None else samples.copy()
            pts = sample_points(lo[missing], hi[missing])
            samples[missing] = float_kernels.det_generalized_jacobian(model, pts.reshape(-1, lo.shape[1])).reshape(len(missing), -1)
        rho = 0.5 * np.sqrt(((hi - lo) ** 2).sum(axis=1))
        at_eps = np.asarray(final, dtype=bool)
        r = reach(samples, v)
        tried = np.flatnonzero(~(r < np.where(at_eps, REACH_FINEST, 1.0 + REACH_SLOPE * (rho - REACH_RADIUS))))
        ok = np.zeros(len(lo), dtype=bool)
        if tried.size:
            ok[tried] = pj(model, lo[tried], hi[tried], order=strong, root=root)
        later = at_eps.copy()  # at epsilon: the box's own test after the subdivision, where that fails
        later[tried] = False
    else:
        ok = pj(model, lo, hi, order=strong if alone else order, root=root)
    if strong is not None and not alone:
        rest = np.flatnonzero(~ok)
        if rest.size:
            ok[rest] = pj(model, lo[rest], hi[rest], order=strong, root=root)
    sub = order if strong is None else strong
    deep = ~ok if final is None else ~ok & np.asarray(final, dtype=bool)
    idx = np.flatnonzero(deep)
    zero_inside = np.zeros(len(lo), dtype=bool)  # by_reach: a float sign change among the box's corners
    if idx.size:
        change = np.zeros(idx.size, dtype=bool)
        ok[idx] = subdivided(model, lo[idx], hi[idx], lambda m, a, b: pj(m, a, b, order=sub, root=root), depth=depth, axis=axis,
                             samples=samples[idx] if by_reach else None, corner_change=change if by_reach else None)
        zero_inside[idx] = change
    if by_reach:
        late = np.flatnonzero(later & ~ok)
        if late.size:
            ok[late] = pj(model, lo[late], hi[late], order=strong, root=root)
    # by_reach: not on a box the subdivision gave up at its corners (a zero of det J* inside,
    # which pa cannot prove away; every such box reached the subdivision)
    rest = np.flatnonzero((~ok & np.asarray(final, dtype=bool) & ~zero_inside) if alone else ~ok)
    if rest.size:
        ok[rest] = pa(model, lo[rest], hi[rest], order=order)
    return ok


def pcs3(model: ChainModel, lo: np.ndarray, hi: np.ndarray, *, final: np.ndarray | None = None,
         depth: int = SUBDIVISION_DEPTH, root: int = 0, strong_only: bool = False,
         axis: Literal["widest", "sensitive"] = "widest", by_reach: bool = False, samples: np.ndarray | None = None) -> np.ndarray:
    """Ours: ``pcs`` with an order-3 test between the two: ``pj2``; where it fails, ``pj3``
    (order-3 Taylor models of ``J*``: on the whole robot's epsilon-wide boxes that ``pc2``
    fails it proves about three in four, and it proves boxes up to about 1.4 times as wide,
    where order 2 proves none); on the boxes still open that the search would store
    (``final``), ``pj3`` on a local subdivision; ``pa2`` on what is left. A box is free when
    one of them proves it, so the map is contained in ``pcs2``'s and ``pc2``'s.
    ``strong_only`` (``pcs3r``): ``pj3`` without ``pj2`` before it (``pcs``); the map is
    then no longer contained in ``pc2``'s by construction, only where ``pj2`` proves no box
    that ``pj3`` fails (none of 44,194 epsilon-wide boxes of 8 random parts of the whole
    robot in the frame of body 2). ``by_reach``, ``samples``: as :func:`pcs` (``pcs3r``)."""
    return pcs(model, lo, hi, order=2, final=final, depth=depth, strong=3, root=root, strong_only=strong_only, axis=axis,
               by_reach=by_reach, samples=samples)


CRITERIA: dict[str, Callable[..., np.ndarray]] = {
    "ia": ia,
    "tm": tm,
    "cf": cf,
    "pa1": lambda model, lo, hi: pa(model, lo, hi, order=1),
    "pa2": lambda model, lo, hi: pa(model, lo, hi, order=2),
    "pa3": lambda model, lo, hi: pa(model, lo, hi, order=3),
    "pj1": lambda model, lo, hi: pj(model, lo, hi, order=1),
    "pj2": lambda model, lo, hi: pj(model, lo, hi, order=2),
    "pj3": lambda model, lo, hi: pj(model, lo, hi, order=3),
    "pj2r": lambda model, lo, hi: pj(model, lo, hi, order=2, root=rooted(model)),
    "pc2": lambda model, lo, hi: pc(model, lo, hi, order=2),
    "pc2r": lambda model, lo, hi: pc(model, lo, hi, order=2, root=rooted(model)),
    "pcs2": lambda model, lo, hi, final=None: pcs(model, lo, hi, order=2, final=final),
    "pcs3": lambda model, lo, hi, final=None: pcs3(model, lo, hi, final=final),
    "pcs3r": lambda model, lo, hi, final=None, samples=None: pcs3(model, lo, hi, final=final, root=rooted(model), strong_only=True,
                                                                  axis="sensitive", by_reach=True, samples=samples),
    "pr1": lambda model, lo, hi: pr(model, lo, hi, order=1),
    "pr2": lambda model, lo, hi: pr(model, lo, hi, order=2),
    "pr3": lambda model, lo, hi: pr(model, lo, hi, order=3),
    "pr2r": lambda model, lo, hi: pr(model, lo, hi, order=2, root=rooted(model)),
    "pr3r": lambda model, lo, hi: pr(model, lo, hi, order=3, root=rooted(model)),
    "fr": fr,
}
FINAL_AWARE = frozenset({"pcs2", "pcs3", "pcs3r"})
"""Criteria that take ``final=`` (bool ``(B,)``: the boxes the search stores if they are
not proven) and spend their stronger test only there."""
SAMPLE_AWARE = frozenset({"pcs3r"})
"""Criteria that take ``samples=`` (the float ``det J*`` at ``probes.sample_points`` of
each box, ``(B, 1 + 2 v)``) from the search's pre-pass instead of computing them."""
GRID_PROOF = frozenset({"pcs2", "pcs3", "pcs3r"})
"""Criteria whose maps prove their singular boxes from a grid of samples
(``probes.proven_singular_grid``, a superset of ``probes.proven_singular``): after
``pcs2`` the boxes left undecided mostly hold a sign change of ``det J*`` that the centre and
face centres miss (on spatial6-full's, 56 % proven singular from those, 90 % from the grid)."""

if tuple(CRITERIA) != NAMES:  # the command line offers NAMES without importing this module
    raise ImportError("smap_core.engine.criterion_names.NAMES must list the names of CRITERIA, in order")

RANK_CRITERIA = frozenset({"pr1", "pr2", "pr3", "pr2r", "pr3r", "fr"})
"""Criteria that prove ``rank J* = m`` (any ``n >= m``); the others prove ``det != 0`` of
a square matrix and need ``n == m``."""


def default_criterion(singularity: str) -> str:
    """The default criterion of a robot whose singularity notion is ``"det"`` or ``"rank"``."""
    return DEFAULT_RANK_CRITERION if singularity == "rank" else DEFAULT_CRITERION


def check_criterion(criterion: str, n: int, task_dim: int, robot: str) -> None:
    """``SmapError`` (one line) where ``criterion`` cannot decide this robot's singularities."""
    if criterion not in CRITERIA:
        raise SmapError(f"unknown criterion {criterion!r}: choose one of {', '.join(CRITERIA)}")
    if n < task_dim:
        raise SmapError(f"robot {robot!r} has {n} free joints for a {task_dim}-dimensional task: J* never has full rank "
                        f"(every configuration is singular); free at least {task_dim} joints")
    if n > task_dim and criterion not in RANK_CRITERIA:
        raise SmapError(f"criterion {criterion!r} tests det J*, but robot {robot!r} is redundant (J* is {task_dim}x{n}, "
                        f"singular where rank J* < {task_dim}): choose one of {', '.join(sorted(RANK_CRITERIA))}")

SKIP_PREPASS = frozenset({"ia"})
"""Criteria the search runs without the float sign-change pre-pass. The pre-pass only
spares the criterion boxes it could never prove (a sign change means a singularity), so
the map is the same with or without it (``tests/engine/test_search.py``); it pays where the
criterion is expensive and fails mostly at the sheet (``pa*``, ``pj*``, ``tm``, ``cf``),
not for ``ia``, which is cheap and fails mostly away from it (planar3, one task: 10.7 s
CPU with the pre-pass, 7.5 s without, the same boxes). The statuses of the stored boxes
("proven singular") are decided after the search either way."""
