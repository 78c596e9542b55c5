"""What the on-demand proofs share: the region, the input checks, box geometry and the proof
of a singular configuration between two points.

The *searched* joints are the robot's free joints but the last (the singularities do not
depend on the last joint: docs/redundant.md, "Why the last joint is not searched"), less
the coordinates the region holds at one value. Every box handed to a certificate holds
the other coordinates at a point, as the maps' evaluation boxes do; a proof on such a box
holds for every value of the last joint.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from smap_core.arith import rounding as rnd
from smap_core.engine import certificates as cert
from smap_core.engine import probes
from smap_core.errors import SmapError
from smap_core.maps.clearance import clearance_kernel, clearance_margin

ATTEMPT_WIDTH = 0.36
"""[rad] Boxes wider than this on a searched side are bisected without a certification
attempt (sound either way: untried is unproven). On spatial6 the order-3 test ``pj3``
proves about two thirds of random 0.2-rad boxes over the whole robot, 44 % of boxes 1.4
times as wide (0.25-0.28 rad) and none twice as wide, with ``J*`` in the spacecraft's
frame; in the frame of body ``certificates.ROOT`` it proves cubes about 1.3 times as wide, so the
limit is 1.3 times 0.28 (200 uniform configurations: ``r_lo >= d / 2`` for 43 % with it
and the other widths scaled alike, 38 % with the widths of the spacecraft's frame)."""
ATTEMPT_WIDTH_RANK = 0.2
"""[rad] The same for a redundant arm's ``pr2``, which proves almost no box wider than 0.1 rad
in 6 searched joints (``benchmarks/bench_spatial7_full.py``)."""

BATCH = 32
"""Boxes per call of the criterion: one call costs about 1.5 ms plus 0.1 ms per box
(spatial6, ``pj2``; ``pj3`` about 0.35 ms per box), so batches amortise the call."""


@dataclass(frozen=True)
class Setting:
    """The robot, the region and the criterion of one proof."""

    robot: Any
    lo: np.ndarray
    """(n,) region lower bounds (the joint limits by default)."""
    hi: np.ndarray
    searched: np.ndarray
    """(n,) bool: the coordinates distances are measured over and boxes vary in."""
    criterion: str
    rank: bool
    """A redundant arm (``rank J* < m``): no proof of a singular configuration exists."""
    smap: Any = None
    attempt_width: float = ATTEMPT_WIDTH
    """[rad] Boxes wider than this are bisected untried (``ATTEMPT_WIDTH``, ``ATTEMPT_WIDTH_RANK``)."""
    root: int = 0
    """The body whose frame ``J*`` is expressed in (``certificates.rooted``: body 2, the
    spacecraft's for a planar chain)."""

    def run(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """The criterion on boxes ``(B, n)``, in batches: ``(B,)`` bool, True = proven free
        (``pj3`` / ``pr2`` on ``J*`` in the frame of body ``root``)."""
        return self._batched(cert.pr, lo, hi)

    def run_ball(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """The criterion's Taylor models with every pivot bounded over the ball inscribed in
        each cube ``(B, n)`` (``certificates.ball_free``, the criterion's order): ``(B,)``
        bool, True = no singular configuration in that ball."""
        return self._batched(cert.ball_free, lo, hi)

    def _batched(self, fn: Any, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """``fn(model, lo, hi, order=, root=)`` (the criterion's order, this root) in batches of ``4 BATCH``."""
        out = np.zeros(len(lo), dtype=bool)
        order = int(self.criterion[-1])
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            for s in range(0, len(lo), 4 * BATCH):
                out[s:s + 4 * BATCH] = fn(self.robot.model, lo[s:s + 4 * BATCH], hi[s:s + 4 * BATCH], order=order, root=self.root)
        return out

    def inside(self, q: np.ndarray) -> np.ndarray:
        """(*batch,) bool: ``q`` (*batch, n) lies in the region."""
        return np.all((q >= self.lo) & (q <= self.hi), axis=-1)


def setting(robot: Any, region: Any, smap: Any) -> Setting:
    """Check the robot, the region and the map (``SmapError``) and build the ``Setting``."""
    if not hasattr(robot, "model") or not hasattr(robot, "joint_names"):
        raise SmapError(f"robot must be a smap_core.Robot (load_robot), got {type(robot).__name__}")
    n = robot.n
    if region is None:
        lo, hi = np.asarray(robot.lower, float), np.asarray(robot.upper, float)
    else:
        try:
            lo, hi = (np.asarray(v, dtype=float) for v in region)
        except (TypeError, ValueError):
            raise SmapError(f"region must be a pair (lo, hi) of {n} numbers each") from None
        if lo.shape != (n,) or hi.shape != (n,):
            raise SmapError(f"region bounds must have shape ({n},) for joints {', '.join(robot.joint_names)}; "
                            f"got {lo.shape} and {hi.shape}")
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
            raise SmapError("region bounds contain NaN")
        if np.any(lo > hi):
            i = int(np.flatnonzero(lo > hi)[0])
            raise SmapError(f"region inverted at {robot.joint_names[i]}: lower {lo[i]} > upper {hi[i]}")
    searched = lo < hi
    searched[-1] = False  # the singularities do not depend on the last joint
    if smap is not None:
        check_map(robot, smap)
    rank = robot.singularity == "rank"
    # Square J*: pj3, order 3 (not the cascade pc2, whose second test costs 3x per failed box and
    # proves few more): at the same budget of boxes it proves them about 1.4 times as far out as
    # pj2, for about 1.7 times the time. A redundant arm: pr2 (pr3 gives the same r_lo there at
    # 2.4 times the time, benchmarks/RESULTS.md).
    root = cert.rooted(robot.model)
    if rank:
        return Setting(robot, lo, hi, searched, "pr2", rank, smap, ATTEMPT_WIDTH_RANK, root)
    return Setting(robot, lo, hi, searched, "pj3", rank, smap, ATTEMPT_WIDTH, root)


def check_map(robot: Any, smap: Any) -> None:
    """``SmapError`` where ``smap`` was computed for another robot."""
    digest = getattr(smap, "robot_digest", "")
    if digest and not robot.matches_digest(digest):
        raise SmapError(f"the map was computed for another robot (digest {digest[:12]}..., robot {robot.digest[:12]}...)")
    if tuple(getattr(smap, "joints", ())) != tuple(robot.joint_names):
        raise SmapError(f"the map's joints {list(smap.joints)} differ from the robot's {list(robot.joint_names)}")


def check_budget(budget: Any, default: int) -> int:
    if budget is None:
        return default
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 0:
        raise SmapError(f"budget must be a whole number of boxes >= 0, got {budget!r}")
    return int(budget)


def box_distance(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, searched: np.ndarray) -> np.ndarray:
    """Float distance from ``q`` (n,) to the nearest point of each box ``(B, n)`` over the
    searched coordinates (0 inside). Not rounded down: callers subtract ``down``."""
    gap = np.maximum(np.maximum(lo - q, q - hi), 0.0)
    return np.sqrt(np.sum(np.where(searched, gap, 0.0) ** 2, axis=-1))


def inscribed_radius(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, searched: np.ndarray) -> np.ndarray:
    """(B,) a radius, rounded down, whose ball around ``q`` (over the searched coordinates)
    lies in the ellipsoid inscribed in each box ``(B, n)`` (exact centre ``c``, half-widths
    ``h``): the ball of radius ``min h - |q - c|`` around ``q`` does."""
    h = np.where(searched, rnd.sub_down(hi, lo) * 0.5, np.inf)  # halving is exact here
    a_lo, a_hi = rnd.sub_down(q, lo), rnd.sub_up(q, lo)  # q - c = ((q - lo) - (hi - q)) / 2
    b_lo, b_hi = rnd.sub_down(hi, q), rnd.sub_up(hi, q)
    dev = np.maximum(np.abs(rnd.sub_down(a_lo, b_hi)), np.abs(rnd.sub_up(a_hi, b_lo))) * 0.5
    dev = np.where(searched, dev, 0.0)
    off = rnd.mul_up(rnd.sqrt_up(float(np.count_nonzero(searched))), dev.max(axis=-1))  # >= |q - c|_2
    return np.maximum(down(rnd.sub_down(h.min(axis=-1), off)), 0.0)


def down(r: np.ndarray | float) -> np.ndarray | float:
    """A float distance (a root of a sum of rounded squares) made a lower bound of the
    exact one: minus ``clearance_margin`` (``TOL + 16 eps |r|``), at least 0."""
    return np.maximum(r - clearance_margin(r), 0.0)


def up(r: np.ndarray | float) -> np.ndarray | float:
    """A float distance made an upper bound of the exact one: plus ``clearance_margin``."""
    return r + clearance_margin(r)


def prove_crossing(st: Setting, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(K,) bool: det J* has opposite *proven* signs at ``a[k]`` and ``b[k]`` (K, n), so (it
    is continuous) a singular configuration lies on the segment between them
    (``probes.point_det_sign``: interval Gaussian elimination at each point)."""
    if len(a) == 0 or st.rank:
        return np.zeros(len(a), dtype=bool)
    s = probes.point_det_sign(st.robot.model, np.concatenate([a, b]))
    return (s[: len(a)] * s[len(a):]) < 0


def bracket_sign_change(det_fn: Any, a: np.ndarray, b: np.ndarray, steps: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Float bisection of segments ``a -> b`` (K, n) whose float det J* signs differ at the
    ends: ``(a', b')`` on the same segments, ``|b' - a'| = |b - a| 2^-steps``, the signs
    still different (a search heuristic: the proof is ``prove_crossing``)."""
    a, b = a.copy(), b.copy()
    sa = np.sign(det_fn(a))
    for _ in range(steps):
        m = 0.5 * (a + b)
        sm = np.sign(det_fn(m))
        same = (sm == sa)[:, None]
        a = np.where(same, m, a)
        b = np.where(same, b, m)
    return a, b


def map_radius(st: Setting, q: np.ndarray) -> np.ndarray:
    """(B,) the radius the loaded map certifies around each ``q`` (B, n) (its certified
    clearance: a ball in its search box that meets none of its boxes), 0 where it certifies
    nothing -- and everywhere when the map holds a coordinate at one value that this proof
    varies (its ball then lies in a slice only)."""
    if st.smap is None or np.any(np.asarray(st.smap.held) & st.searched):
        return np.zeros(len(q))
    c = st.smap.certified_clearance(q)
    return np.where(np.asarray(c.outside), 0.0, np.asarray(c.value, dtype=float))


NEAR_STEPS = (0.25, 0.5, 1.0, 2.0)
"""[rad] The radii ``map_radius_at`` fetches the map's boxes within, in turn, until one is found."""


def map_radius_at(st: Setting, q: np.ndarray) -> float:
    """``map_radius`` at one configuration ``q`` (n,) from the map's k-d tree
    (``SMap.boxes_near``) instead of its distance index, which a large map builds in about a
    second (the whole-robot map: 1.1 s) and a proof at one configuration does not need: the
    same certified clearance (``SMap.certified_clearance``: ``min(d, f)`` less the rounding
    margin, ``d`` the distance to the nearest box over the map's searched coordinates, ``f``
    to the faces of ``SMap.complete_box``), except that beyond 2 rad of boxes ``d`` counts as
    2 rad (a lower bound). 0 where ``map_radius`` gives 0. Where the index is built already
    (``SMap.indexed``: the explorer, ``warm``) it answers, in a tenth of the time."""
    smap = st.smap
    if smap is None or np.any(np.asarray(smap.held) & st.searched):
        return 0.0
    sub = np.asarray(smap.searched)
    if smap.indexed or not sub.any():
        return float(map_radius(st, q[None])[0])
    d = NEAR_STEPS[-1]
    for reach in NEAR_STEPS:
        idx = smap.boxes_near(q, reach)
        near = box_distance(q, smap.lower[idx], smap.upper[idx], sub) if idx.size else np.zeros(0)
        if near.size and float(near.min()) <= reach:
            d = float(near.min())
            break
    m_lo, m_hi = smap.complete_box()
    qs = q[sub][None]
    value = clearance_kernel(qs, np.array([d]), np.zeros_like(qs), m_lo[sub], m_hi[sub])[0]  # the map's own formula
    return float(value[0])


def warm(robot: Any, smap: Any = None, *, index: bool = True) -> None:
    """Load what the proofs run, once, outside their timing: the criterion's compiled
    kernels on one small box, the float det J*, the proof of a sign, and the map's k-d tree
    and (``index``: for ``certify_path``) its distance index."""
    st = setting(robot, None, smap)
    c = 0.5 * (st.lo + st.hi)
    w = np.where(st.searched, 1e-3, 0.0)
    st.run((c - w)[None], (c + w)[None])
    if not st.rank:
        robot.det_generalized_jacobian(c)
        probes.point_det_sign(robot.model, c[None])
    if smap is not None:
        smap.boxes_near(c, 0.0)
        if index:
            map_radius(st, c[None])
