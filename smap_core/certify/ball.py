"""Certified clearance at one configuration: ``certify_clearance``.

Method (the measurements behind the choices: docs/certify.md)
-------------------------------------------------------------
``r_lo`` -- first the balls around ``q`` (``ball_radius``): a few cubes ``[q - r, q + r]``
(``BALL_FRACTIONS`` of the float distance to the nearest sign change, capped by
``BALL_CAPS``; from ``BALL_SKIP`` on only after the cover, where it proved nothing) in one call of the criterion's Taylor models with every pivot bounded over
the ball inscribed in the cube (``certificates.ball_free``: the linear part by its
Euclidean norm, not the sum of its magnitudes, so the proof reaches about 1.1 times as far
near a singular sheet, up to 1.7 times); the largest ball proven, rounded down
(``common.inscribed_radius``), is the floor of the cover. Then a best-first cover of the ball. The cube ``[q - R, q + R]`` (``R = R_CAP``
over the searched joints, clipped to the region) is cut at ``q - w0`` and ``q + w0`` on
every searched joint; the inner cube enters as its ``2^k`` orthants (``q`` at a corner
of each: smaller boxes, which the criterion proves further out than one cube around
``q``). Every round tries the open boxes nearest to ``q`` (a shell ``SHELL`` thick, at
most ``CALL_MAX``) in one call of the engine's criterion (``pj3`` for a square J*, the
rank test ``pr2`` for a redundant arm: ``smap_core.engine.certificates``). A proven box
is done; a box not proven is bisected along its widest searched side (cut at ``q`` on
every side when it holds ``q`` inside). A box wider than the setting's attempt width is bisected
untried. Boxes outside the region are dropped (nothing is claimed there), and with a
map, boxes inside the ball the map already certifies. When the budget is spent, or the
nearest open box lies at the goal (``ENOUGH`` of the float distance to the nearest sign
change; the first cube's half-width where that lies beyond it),

    r_lo = min(distance from q to the nearest box not proven, the cube's unclipped faces),

rounded down (``common.down``). Every point of the region within ``r_lo`` of ``q`` lies
in the cube, so in the union of the boxes (every cut point is shared by the two sides,
so they leave no gap), and in no unproven box, hence in a proven one. Best-first makes
``r_lo`` grow as fast as the criterion allows: the nearest unproven boxes are always
the next ones refined; boxes inside the ball already proven are not tried. ``w0`` comes from the float distance to the nearest sign change
the ``r_hi`` search saw: a guess that only sizes the first boxes (a bad guess costs
boxes, never soundness).

``r_hi`` (square J* only) -- a search heuristic finds sign changes of the float det J*
along rays from ``q`` (down the float gradient of det J* and along fixed directions),
brackets the nearest few by float bisection, and the signs at the two bracket points are
*proven* (``common.prove_crossing``). Opposite proven signs prove a singular
configuration on the segment between them, both within ``r_hi`` of ``q`` (rounded up).
A redundant arm gets no ``r_hi``: a rank loss has no sign.

The map, when given, is a cache: its certified clearance (``SMap.certified_clearance``:
the ball lies in its search box and meets none of its boxes) is taken when larger. Far
from the sheets (``MAP_FROM``) the cover starts from the map's boxes instead of the cube
(``map_search``): every point of the map's search box (``SMap.complete_box``) outside its
boxes is proven free by the map, so the open boxes are the map's boxes within the reach
(``SMap.boxes_near``, clipped to the region), refined best-first as above; ``r_lo`` is the
distance to the nearest part not proven, at most the reach (``MAP_STOP`` of the float
distance, and the faces of the map's search box inside the region). ``r_lo`` is the
largest of the ball's, the cover's and the map's radii.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from smap_core.certify.common import (Setting, box_distance, bracket_sign_change, check_budget,
                                      down, inscribed_radius, map_radius_at, prove_crossing, setting, up)
from smap_core.engine.search import _widest, bisect
from smap_core.errors import SmapError
from smap_core.maps.clearance import ClearanceCertificate

DEFAULT_BUDGET = 96
"""Boxes tried by default with 5 searched joints (spatial6: the 32 orthants and a shell
around them; interactive in the explorer), doubled per further joint (spatial7: 192)."""
R_CAP = 2.0
"""[rad] Half-width of the cube the cover starts from: the largest ``r_lo`` ever given."""
W0_MAX = 0.30
"""[rad] Largest half-width of the first cube tried, as its 2^k orthants (``q`` at a
corner of each). Far from the singular sheets the cover's ``r_lo`` stops at this
half-width within the default budget (the cells around the first cube are too many to
try), so it is as large as the orthants are still proven there: on spatial6 (500 uniform
configurations, ``benchmarks/bench_certify.py``'s nearest-point distance ``d'``) ``r_lo >= d'/2``
for 59.6 % at 0.22, 62.0 % at 0.26, 63.4 % at 0.30 and 62.4 % at 0.33 (where ``d' >= 0.4``:
9.2 %, 16.9 %, 21.5 %, 19.0 %), the time about the same."""
W0_FRACTION = 0.5
"""The first box's half-width as a fraction of the float distance to the nearest sign
change the ``r_hi`` search saw (the orthants reach 0.5-0.75 of it near a sheet)."""
SHELL = 0.04
"""[rad] A round tries the boxes within this of the nearest open box's distance (the
nearest shell: boxes farther out matter only once the nearer ones are proven), in one
call of at most ``CALL_MAX`` boxes: a call costs more than its boxes (about 1.5 ms on a
quiet core, plus 0.1 ms per box), so rounds are few and wide."""
CALL_MAX = 128
"""Most boxes one round tries."""
W0_RANK = 0.078
"""[rad] The first cube's half-width for a redundant arm (6 searched joints, 64 orthants):
0.06 with ``J*`` in the spacecraft's frame, 1.3 times that in the frame of body
``certificates.ROOT`` (spatial7, 200 uniform configurations: median ``r_lo`` 0.135 rad instead
of 0.104; 0.09 and 0.1 stop at themselves, their outer cells unproven within the budget)."""
MIN_WIDTH = 1e-9
"""[rad] A box this narrow that is not proven is not bisected further."""
_RAYS = 16
"""Fixed directions the ``r_hi`` search tries beside the informed ones."""
_PROVE = 3
"""Sign changes (the nearest along the rays) whose signs the ``r_hi`` search proves."""
_SAMPLES = 48
"""Float det J* samples along each ray of the ``r_hi`` search."""


BALL_FRACTIONS = np.array([0.3, 0.4, 0.5, 0.6, 0.7, 0.85])
"""The balls around ``q`` tried first, in one call: these fractions of the float distance
to the nearest sign change the ``r_hi`` search saw, each capped by ``BALL_CAPS``."""
BALL_CAPS = np.array([0.1, 0.125, 0.145, 0.165, 0.18, 0.2])
"""[rad] Caps of the balls tried: far from the singular sheets order 3 proves balls up to
about 0.1-0.15 rad around ``q`` with ``J*`` in the spacecraft's frame (on spatial6: of 150
uniform configurations, a ball of 0.35 times ``min(r_float, 0.3)`` for half, none of 0.95
times it), about 1.3 times that in the frame of body ``certificates.ROOT``; so there the balls
tried are a ladder below that instead of fractions of a distance they never reach."""
BALL_SKIP = 0.4
"""[rad] Where the float distance to the nearest sign change is at least this, the balls
come after the cover and only where it proved nothing: the first cube's orthants
(half-width ``W0_FRACTION`` of that distance, 0.2 rad here) then reach as far as the
largest ball (``BALL_CAPS``), and the balls' call is saved. On spatial6 (400 uniform
configurations, twice each; balls skipped there altogether): ``r_lo >= d'/2`` 59.2 % with
or without the balls, mean ``r_lo`` 0.1727 against 0.1741 rad, CPU median 14.8-15.0
against 15.8-16.3 ms; but ``r_lo > 0`` for 97.2 % of 1,000 instead of 98.7 %, which the
late balls restore."""
MAP_FROM = 0.3
"""[rad] With a map loaded, where the float distance to the nearest sign change is at least
this, the cover refines the map's boxes near ``q`` (``map_search``) instead of the cube
around ``q``: the map proves every point outside its boxes, so only their parts near ``q``
are tried. On spatial6 with ``data/spatial6-full.h5`` (500 uniform configurations, the whole budget,
``benchmarks/bench_certify.py``'s ``d'``): ``r_lo >= d'/2`` for 93.6 % (93.0 % from 0.2 rad
on; the grid cover with the map's clearance as its floor: 74.7 %); nearer the sheets the
cube's orthants, sized by that distance, prove more (0.1-0.2 rad: 96 % against 88 %)."""
MAP_STOP = 0.6
"""The map cover stops where its radius reaches this fraction of the float distance to the
nearest sign change (the sheet lies about there: beyond, every box tried is nearer to it); with the whole budget,
where that distance is 0.4 rad or more, the same ``r_lo >= d'/2`` (94 %) in 6.1 ms instead
of 11.6 ms (median; 0.75: the same; at 1: 14 ms)."""
MAP_REACH = 1.0
"""[rad] The farthest the map cover looks (``SMap.boxes_near``): where no sign change was
seen, the map's boxes within ``R_CAP`` are tens of thousands (tens of ms to fetch and
clip); 1 rad holds about a tenth of them."""
MAP_WIDTH = 0.18
"""[rad] The map cover bisects the map's boxes wider than this before trying them (the cube's
cells: ``ATTEMPT_WIDTH``): a map keeps the boxes its criterion could not prove, near a
sheet, so at their full width (up to 0.44 rad on the whole-robot map) the first rounds
prove almost none of them. On spatial6 with ``data/spatial6-full.h5`` (500 uniform
configurations): 0.2-0.4 rad from a sheet median 11.8 ms instead of 15.8 ms, p95 18.4 ms
instead of 20.3 ms, the same ``r_lo >= d'/2`` (93 %; 0.12: 12.3 ms)."""
BALL_RANK = np.array([0.005, 0.015, 0.04])
"""[rad] The balls tried for a redundant arm (no float guess: a rank loss has no sign),
after the cover and only where it proved nothing: on spatial7 they give the same median
``r_lo`` as the cover alone, and ``r_lo > 0`` for all of 200 uniform configurations
instead of 95 %."""


ENOUGH = 0.55
"""The proof stops once ``r_lo`` is at least this fraction of the float distance to the
nearest sign change the ``r_hi`` search saw (``certify_clearance(enough=)``; None: the
whole budget): beyond, each further step costs more and the interval ``[r_lo, r_hi]``
already brackets the distance within about a factor 2. Near a sheet the balls prove it
in their one call, far from the sheets the map. The cube's cover stops sooner, at its
first cube's half-width ``w0``, where that goal lies beyond it: the cells around the first
cube are proven a few at a time and the rest of the budget seldom moves ``r_lo``. On
spatial6 (1,000 uniform configurations, ``benchmarks/bench_certify.py`` against ``--full``):
with ``data/spatial6-full.h5`` as the cache median 2.9 ms instead of 10.0 ms, p95 12.9 ms
instead of 16.7 ms, ``r_lo >= d'/2`` for 94.2 % instead of 94.4 %; without a map median
4.5 ms instead of 10.2 ms, p95 14.0 ms instead of 16.1 ms, 62.4 % either way (the cube's
cover run on to the goal: median 9.2 ms, 62.4 %). 0.5 gives about the same; at 0.6 the
balls reach it less often (0.1-0.2 rad from a sheet 11.8 ms instead of 3.4, 300
configurations)."""


def certify_clearance(robot: Any, q: Any, *, region: Any = None, smap: Any = None,
                      budget: int | None = None, enough: float | None = ENOUGH) -> ClearanceCertificate:
    """A certified interval ``[r_lo, r_hi]`` of the distance from ``q`` to the nearest
    singular configuration (Euclidean over the searched joints, inside ``region``).

    ``q`` (n,): the robot's full joint vector; ``region`` ``(lo, hi)`` (n,) each, default
    the joint limits; ``smap`` a loaded map of this robot, used as a cache; ``budget`` the
    boxes the cover may try (default ``DEFAULT_BUDGET``; 0: the map only), beside the few
    balls tried first (at most ``len(BALL_FRACTIONS)``, in one call; ``boxes`` counts both);
    ``enough`` where the proof stops (``ENOUGH``: that fraction of the float distance to
    the nearest sign change; None: it spends the budget; a redundant arm has no such
    distance and always spends it).
    Outside the region nothing is certified (``inside`` False, ``r_lo`` 0). Bad input
    (shape, NaN or inf, a map of another robot, a bad budget) raises ``SmapError``.
    """
    start = time.perf_counter()
    st = setting(robot, region, smap)
    q = check_q(robot, q, "q")
    budget = check_budget(budget, DEFAULT_BUDGET * 2 ** max(int(st.searched.sum()) - 5, 0))
    enough = check_enough(enough)
    if not bool(st.inside(q)):
        i = int(np.flatnonzero((q < st.lo) | (q > st.hi))[0])
        msg = (f"outside the region: {robot.joint_names[i]} = {q[i]:.6g} is not in [{st.lo[i]:.6g}, {st.hi[i]:.6g}]; "
               "nothing is certified")
        return ClearanceCertificate(0.0, None, False, time.perf_counter() - start, 0, "none", msg)
    r_map = map_radius_at(st, q)
    r_hi, witness, r_float = (None, None, np.inf) if st.rank else singular_witness(st, q)
    # the float guess only sizes the first box tried; a redundant arm has none (no sign)
    w0 = min(W0_MAX, W0_FRACTION * r_float) if not st.rank else W0_RANK
    by_map = False  # the map's boxes refined gave r_lo
    if st.rank:  # the cover first; the balls only where it proves nothing (5 % of spatial7's configurations)
        r_box, tried = ball_search(st, q, max(budget - len(BALL_RANK), min(budget, 1)), floor=r_map, w0=w0)
        if r_box == 0.0:
            r_ball, more = ball_radius(st, q, BALL_RANK[: budget - tried])
            r_box, tried = r_ball, tried + more
    else:
        radii = np.unique(np.minimum(BALL_FRACTIONS * r_float, BALL_CAPS)) if budget else np.zeros(0)
        late = r_float >= BALL_SKIP  # far from the sheets: the balls only where the cover proves nothing
        r_ball, tried = ball_radius(st, q, radii) if not late else (0.0, 0)  # beside the budget: a few cubes, one call
        goal = np.inf if enough is None else enough * r_float  # the proof stops there
        floor = max(r_map, r_ball)
        found = None
        if floor >= goal:  # the balls or the map prove enough already
            r_box, more = 0.0, 0
        else:
            if budget > 0 and r_float >= MAP_FROM:  # far from the sheets, with a map: its boxes refined
                found = map_search(st, q, budget, floor=floor, reach=min(R_CAP, MAP_STOP * r_float, goal))
            r_box, more = found if found is not None else ball_search(st, q, budget, floor=floor, w0=w0,
                                                                      reach=goal if enough is None else min(goal, w0))
        by_map = found is not None and found[0] > floor
        if late and r_box == 0.0 and floor < goal:
            r_ball, tried = ball_radius(st, q, radii)
        r_box, tried = max(r_box, r_ball), tried + more
    r_lo, source = (r_box, "boxes") if r_box >= r_map and r_box > 0 else (r_map, "map" if r_map > 0 else "none")
    if source == "boxes" and by_map:
        source = "map and boxes"
    seconds = time.perf_counter() - start
    hi_text = "no singular configuration proven" if r_hi is None else f"a singular configuration within {r_hi:.4g} rad"
    if st.rank:
        hi_text = "no upper bound (a rank loss has no proof)"
    msg = f"certified clearance {r_lo:.4g} rad ({source}); {hi_text}; {tried} boxes, {1e3 * seconds:.1f} ms"
    return ClearanceCertificate(float(r_lo), r_hi, True, seconds, tried, source, msg, witness)


def check_enough(enough: Any) -> float | None:
    """``enough`` as a positive float or None; ``SmapError`` otherwise."""
    if enough is None:
        return None
    if isinstance(enough, bool) or not isinstance(enough, (int, float, np.integer, np.floating)) or not (
            np.isfinite(enough) and enough > 0):
        raise SmapError(f"enough must be a positive number (a fraction of the float distance) or None, got {enough!r}")
    return float(enough)


def check_q(robot: Any, q: Any, what: str) -> np.ndarray:
    """``q`` as a float vector ``(n,)``, finite; ``SmapError`` otherwise."""
    q = robot.check_q(q, what)
    if q.shape != (robot.n,):
        raise SmapError(f"{what} must be one configuration of shape ({robot.n},), got shape {q.shape}")
    return q


def ball_radius(st: Setting, q: np.ndarray, radii: np.ndarray) -> tuple[float, int]:
    """The largest of the balls of ``radii`` around ``q`` proven free in one call
    (``Setting.run_ball`` on the cubes ``[q - r, q + r]`` over the searched joints, not
    clipped to the region: a ball proven beyond the limits is proven inside them), as a
    radius rounded down (``inscribed_radius``), 0 if none; and the cubes tried."""
    S = st.searched
    radii = np.asarray(radii, dtype=float)
    radii = radii[np.isfinite(radii) & (radii > 0)]
    if not S.any() or radii.size == 0:
        return 0.0, 0
    lo = np.where(S, q - radii[:, None], q)
    hi = np.where(S, q + radii[:, None], q)
    ok = st.run_ball(lo, hi)
    if not ok.any():
        return 0.0, int(radii.size)
    return float(inscribed_radius(q, lo[ok], hi[ok], S).max()), int(radii.size)


def _orthants(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, searched: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boxes ``(B, n)`` that hold ``q`` cut at ``q`` on every searched joint (``2^k`` children
    each, empty ones dropped; the children share the cut, so no gaps)."""
    S = np.flatnonzero(searched)
    bits = (np.arange(2 ** len(S))[:, None] >> np.arange(len(S))[None, :]) & 1  # (2^k, k)
    clo = np.repeat(lo, len(bits), axis=0)
    chi = np.repeat(hi, len(bits), axis=0)
    upper = np.tile(bits, (len(lo), 1)).astype(bool)
    clo[:, S] = np.where(upper, q[S], clo[:, S])
    chi[:, S] = np.where(upper, chi[:, S], q[S])
    keep = np.all(np.where(searched, chi > clo, True), axis=1)
    return clo[keep], chi[keep]


def _cube(st: Setting, q: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The cube ``[q - r, q + r]`` over the searched joints clipped to the region, and the
    distance to its faces that the region did not clip (beyond those nothing is proven)."""
    S = st.searched
    lo = np.where(S, np.maximum(q - r, st.lo), q)
    hi = np.where(S, np.minimum(q + r, st.hi), q)
    faces = np.concatenate([(q - lo)[S & (lo > st.lo)], (hi - q)[S & (hi < st.hi)]])
    return lo, hi, float(faces.min()) if faces.size else np.inf


def _initial_boxes(st: Setting, q: np.ndarray, c_lo: np.ndarray, c_hi: np.ndarray, w0: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The cube ``[c_lo, c_hi]`` cut at ``q - w0`` and ``q + w0`` on every searched joint: the
    inner cube ``[q - w0, q + w0]`` (tried first) and up to ``3^k - 1`` cells around it,
    which share their float cut points (no gaps)."""
    S = np.flatnonzero(st.searched)
    edges = []
    for j in S:
        e = [c_lo[j]]
        for cut in (q[j] - w0, q[j] + w0):
            if e[-1] < cut < c_hi[j]:
                e.append(cut)
        e.append(c_hi[j])
        edges.append(np.array(e))
    grids = np.meshgrid(*[np.arange(len(e) - 1) for e in edges], indexing="ij")
    idx = np.stack([g.reshape(-1) for g in grids], axis=1)
    lo = np.repeat(c_lo[None], len(idx), axis=0)
    hi = np.repeat(c_hi[None], len(idx), axis=0)
    for col, (j, e) in enumerate(zip(S, edges)):
        lo[:, j], hi[:, j] = e[idx[:, col]], e[idx[:, col] + 1]
    return lo, hi


def _within(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, S: np.ndarray, radius: float) -> np.ndarray:
    """(B,) bool: every point of the box lies within ``radius`` of ``q`` (its farthest corner,
    rounded up)."""
    far = np.sqrt(np.sum(np.where(S, np.maximum(np.abs(lo - q), np.abs(hi - q)), 0.0) ** 2, axis=1))
    return up(far) < radius


def ball_search(st: Setting, q: np.ndarray, budget: int, *, floor: float = 0.0,
                r_cap: float = R_CAP, w0: float = W0_MAX, reach: float = np.inf) -> tuple[float, int]:
    """Best-first cover of the ball around ``q`` (module docstring).

    Returns ``(r_lo, boxes tried)``; ``r_lo`` is rounded down. ``floor``: a radius already
    certified (the map's, the ball's): boxes inside that ball are not tried. ``w0``: half-width of the first box tried (``_initial_boxes``).
    """
    S = st.searched
    c_lo, c_hi, face = _cube(st, q, r_cap)
    if not S.any():  # nothing varies: the ball is the point q itself
        if budget < 1:
            return 0.0, 0
        return (float(down(r_cap)) if bool(st.run(c_lo[None], c_hi[None])[0]) else 0.0), 1
    lo, hi = _initial_boxes(st, q, c_lo, c_hi, w0)
    inner = box_distance(q, lo, hi, S) == 0  # the inner cube: tried as its 2^k orthants
    olo, ohi = _orthants(q, lo[inner], hi[inner], S)
    lo, hi = np.concatenate([lo[~inner], olo]), np.concatenate([hi[~inner], ohi])
    r, tried = _refine(st, q, lo, hi, budget, floor=floor, reach=min(face, r_cap, reach))
    return float(down(r)), tried


def map_search(st: Setting, q: np.ndarray, budget: int, *, floor: float = 0.0,
               reach: float = R_CAP) -> tuple[float, int] | None:
    """Best-first refinement of the loaded map's boxes near ``q`` (module docstring): the
    map certifies every point of its search box outside its boxes, so only the parts of its
    boxes near ``q`` need a proof. Returns ``(r_lo, boxes tried)`` (``r_lo`` rounded down),
    or None where the map cannot serve (it holds or does not search a coordinate this proof
    varies, or ``q`` lies outside its search box)."""
    smap, S = st.smap, st.searched
    if smap is None or not S.any() or np.any(S & ~np.asarray(smap.searched)):
        return None
    held = np.asarray(smap.held)
    m_lo, m_hi = smap.complete_box()
    if np.any(held & (q != m_lo)) or np.any((q < m_lo) | (q > m_hi)):
        return None
    # beyond the faces of the map's search box inside the region, the map certifies nothing;
    # beyond the region's farthest corner there is nothing left to prove
    faces = np.concatenate([(q - m_lo)[S & (m_lo > st.lo)], (m_hi - q)[S & (m_hi < st.hi)]])
    corner = float(up(np.sqrt(np.sum(np.where(S, np.maximum(q - st.lo, st.hi - q), 0.0) ** 2))))
    reach = min(reach, MAP_REACH, float(faces.min()) if faces.size else np.inf)
    if corner < reach:  # every box meeting the region is fetched: the region itself bounds r_lo
        idx, reach = smap.boxes_near(q, corner), R_CAP
    else:
        idx = smap.boxes_near(q, reach)
    lo, hi = smap.lower[idx], smap.upper[idx]
    cut = np.asarray(smap.searched) & ~S  # coordinates the map searches and the region holds at q's value
    meet = np.all(np.where(cut, (lo <= q) & (q <= hi), True), axis=1)
    lo = np.where(S, np.maximum(lo[meet], st.lo), q)  # the parts inside the region, at q off the searched joints
    hi = np.where(S, np.minimum(hi[meet], st.hi), q)
    keep = np.all(np.where(S, lo <= hi, True), axis=1)
    lo, hi = lo[keep], hi[keep]
    at_q = np.all(np.where(S, (lo < q) & (q < hi), True), axis=1)  # a box holding q: tried as its orthants
    if at_q.any():
        olo, ohi = _orthants(q, lo[at_q], hi[at_q], S)
        lo, hi = np.concatenate([lo[~at_q], olo]), np.concatenate([hi[~at_q], ohi])
    r, tried = _refine(st, q, lo, hi, budget, floor=floor, reach=reach, widest=MAP_WIDTH)
    return float(down(r)), tried


def _refine(st: Setting, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, budget: int, *,
            floor: float, reach: float, widest: float | None = None) -> tuple[float, int]:
    """The best-first loop over the open boxes ``(B, n)``: every round tries the nearest
    shell, a box not proven is bisected. Returns the float distance to the nearest box not
    proven (at most ``reach``; not rounded down) and the boxes tried."""
    S = st.searched
    if floor > 0:  # boxes inside the ball already certified need no proof
        keep = ~_within(q, lo, hi, S, floor)
        lo, hi = lo[keep], hi[keep]
    # each open box's distance to q and widest searched side, kept beside it (computed once per box)
    dist, width = box_distance(q, lo, hi, S), _widest(lo, hi, S)[1]
    stuck = np.inf
    tried = 0
    for _ in range(10_000):
        if len(lo) == 0 or tried >= budget:
            break
        d_min = float(dist.min())
        if d_min >= min(stuck, reach) * (1.0 - 1e-9):  # (a cut at q +- w0 lies w0 away only to rounding)
            break  # the nearest open box lies beyond a box that cannot be refined, or beyond the reach
        shell = dist <= d_min + SHELL
        wide = shell & (width > (st.attempt_width if widest is None else widest))
        if wide.any():  # bisect the wide boxes of the nearest shell, untried, then look again
            clo, chi = bisect(lo[wide], hi[wide], S)
            lo, hi = np.concatenate([lo[~wide], clo]), np.concatenate([hi[~wide], chi])
            dist = np.concatenate([dist[~wide], box_distance(q, clo, chi, S)])
            width = np.concatenate([width[~wide], _widest(clo, chi, S)[1]])
            continue
        cand = np.flatnonzero(shell)
        attempt = cand[np.argsort(dist[cand], kind="stable")][: min(CALL_MAX, budget - tried)]
        ok = st.run(lo[attempt], hi[attempt])
        tried += int(attempt.size)
        failed = attempt[~ok]
        narrow = width[failed] < MIN_WIDTH
        if narrow.any():
            stuck = min(stuck, float(dist[failed[narrow]].min()))
        split = failed[~narrow]
        # a box with q strictly inside: cut at q on every searched joint at once
        at_q = np.all(np.where(S, (lo[split] < q) & (q < hi[split]), True), axis=1)
        clo, chi = bisect(lo[split[~at_q]], hi[split[~at_q]], S)
        if at_q.any():
            olo, ohi = _orthants(q, lo[split[at_q]], hi[split[at_q]], S)
            clo, chi = np.concatenate([clo, olo]), np.concatenate([chi, ohi])
        if floor > 0:  # boxes inside the ball already certified need no proof
            keep = ~_within(q, clo, chi, S, floor)
            clo, chi = clo[keep], chi[keep]
        done = np.zeros(len(lo), dtype=bool)
        done[attempt] = True  # proven, bisected, or too narrow (then ``stuck`` bounds r_lo)
        lo = np.concatenate([lo[~done], clo])
        hi = np.concatenate([hi[~done], chi])
        dist = np.concatenate([dist[~done], box_distance(q, clo, chi, S)])
        width = np.concatenate([width[~done], _widest(clo, chi, S)[1]])
    return min(stuck, float(dist.min()) if dist.size else np.inf, reach), tried


def _ray_limit(st: Setting, q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(R,) largest t with ``q + t u`` in the region, for directions ``u`` (R, n)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_hi = np.where(u > 0, (st.hi - q) / u, np.inf)
        t_lo = np.where(u < 0, (st.lo - q) / u, np.inf)
    return np.minimum(np.min(t_hi, axis=1), np.min(t_lo, axis=1))


def singular_witness(st: Setting, q: np.ndarray, *, reach: float = R_CAP
                     ) -> tuple[float | None, tuple[np.ndarray, np.ndarray] | None, float]:
    """``(r_hi, (a, b), r_float)``: a proven singular configuration on the segment ``a -> b``,
    both within ``r_hi`` of ``q`` (rounded up), or ``(None, None, ...)`` (module docstring);
    ``r_float`` the float distance of the nearest sign change seen along the rays (inf if
    none; a guess, never a proof)."""
    S = st.searched
    det_fn = st.robot.det_generalized_jacobian
    d0 = float(det_fn(q))
    if not np.isfinite(d0) or d0 == 0.0:
        return None, None, 0.0
    h = 1e-6
    probe = q + h * np.eye(len(q))
    g = (det_fn(probe) - d0) / h  # forward differences: only a direction to look along
    dirs = [-np.sign(d0) * g]
    rng = np.random.default_rng(0)
    dirs += list(rng.normal(size=(_RAYS, len(q))))
    u = np.where(S, np.array(dirs), 0.0)
    norm = np.linalg.norm(u, axis=1)
    u = u[norm > 0] / norm[norm > 0, None]
    if len(u) == 0:
        return None, None, np.inf
    t_max = np.minimum(_ray_limit(st, q, u), reach)
    t = np.linspace(0.0, 1.0, _SAMPLES + 1)[1:]
    pts = q + (t[None, :, None] * t_max[:, None, None]) * u[:, None, :]  # (R, S, n)
    pts = np.clip(pts, st.lo, st.hi)
    det = det_fn(pts.reshape(-1, len(q))).reshape(pts.shape[:2])
    change = np.sign(det) != np.sign(d0)
    rows = np.flatnonzero(change.any(axis=1))
    if rows.size == 0:
        return None, None, np.inf
    first = np.argmax(change[rows], axis=1)
    dist = np.linalg.norm(np.where(S, pts[rows, first] - q, 0.0), axis=1)
    r_float = float(dist.min())
    nearest = np.argsort(dist)[:_PROVE]  # the nearest few sign changes only: each proof costs an interval evaluation
    rows, first = rows[nearest], first[nearest]
    b = pts[rows, first]
    a = np.where((first > 0)[:, None], pts[rows, np.maximum(first - 1, 0)], q)
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    for pa, pb in (bracket_sign_change(det_fn, a, b, steps=20), (a, b)):
        ok = prove_crossing(st, pa, pb)
        if ok.any():
            r = np.maximum(np.linalg.norm(np.where(S, pa - q, 0.0), axis=1), np.linalg.norm(np.where(S, pb - q, 0.0), axis=1))
            r = np.where(ok, r, np.inf)
            i = int(np.argmin(r))
            if best is None or r[i] < best[0]:
                best = (float(r[i]), pa[i].copy(), pb[i].copy())
            break
    if best is None:
        return None, None, r_float
    return float(up(best[0])), (best[1], best[2]), r_float
