"""Planning with a map: the paper's projected-gradient planner (Section IV-C, eq. 23-27),
its manipulability-constrained baseline (Fig. 4), and guaranteed polylines.

Costs
-----
``cost`` is a string or a callable ``q (n,) -> (value, gradient (n,))``:

* ``"joint:I"`` -- gamma(q) = q_I, the I-th *free joint counted from 1* (the paper's
  ``gamma(q) = q_3`` is ``"joint:3"``), or ``"joint:NAME"`` with a joint name;
* ``"goal:Q"`` -- gamma(q) = 1/2 ||q - Q||^2, ``Q`` comma-separated (n values).

The same 1-based convention holds for the API, the CLI and ``mask`` given as joint
numbers.  A ``mask`` of booleans (n,) is also accepted.

Guarantee
---------
The constraint of eq. 23 is taken on the *certified clearance* ``c_s`` (``SMap.clearance``:
the distance d_s to the boxes -- exact, or the paper's spheres with ``method="sphere"`` --
capped by the distance to the search box's faces over the searched joints), not on d_s
alone: near a face of the search box d_s says nothing about what lies beyond it.  Every
accepted step of ``plan`` ends at a point with c_s >= Delta, so the ball of radius Delta
around it lies in the search box and holds no singular configuration; the point is in
the joint limits, and the step's segment stays in the search box (both ends do) and
passes the *exact* segment test (``SMap.segment_intersects``): it meets no box of the
map, hence crosses no singular configuration.  ``PlanResult.clearances`` reports c_s
along the iterates, ``distances`` the paper's d_s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from smap_core.errors import SmapError
from smap_core.maps.clearance import PathCertificate, clearance_margin, join_path_certificates
from smap_core.maps.smap import SMap

CostFn = Callable[[np.ndarray], tuple[float, np.ndarray]]
StepCertifier = Callable[[np.ndarray, float], PathCertificate]
"""``(path (m, n), margin) -> PathCertificate``: the path certificate the planner is given
(``smap_core.certify.certify_path`` bound to a robot, a region and a map)."""


@dataclass
class PlanResult:
    """Outcome of a planner run (like scipy's ``OptimizeResult``)."""

    x: np.ndarray
    """(n,) the last accepted configuration."""
    iterates: np.ndarray
    """(k+1, n) q_0, ..., q_k."""
    distances: np.ndarray
    """(k+1,) d_s along the iterates (nan without a map)."""
    dets: np.ndarray
    """(k+1,) det J* along the iterates (nan without a robot, and for a redundant arm, whose J* is not square)."""
    costs: np.ndarray
    """(k+1,) gamma along the iterates."""
    steps: np.ndarray
    """(k,) the accepted step sizes beta."""
    nit: int
    success: bool
    status: Literal["gradient", "beta_min", "max_iter", "direct", "refined", "no_path"]
    message: str
    method: str = "exact"
    extra: dict[str, Any] = field(default_factory=dict)
    clearances: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(k+1,) certified clearance c_s along the iterates (``SMap.clearance``; empty without a map)."""
    sigma_mins: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(k+1,) smallest singular value of J* along the iterates (nan without a robot): the float
    measure beside a map of ``rank J* < 6`` (``smap_core.maps.measure``)."""
    certificate: PathCertificate | None = None
    """``verify="certificate"``: the path certificate of the iterates' polyline (every step
    certified free at ``delta``, joined by ``join_path_certificates``); None for the map-only
    verification."""
    verify: str = "map"
    """How the steps were verified: "map" (the paper's: clearance and segment test on the map)
    or "certificate" (the on-demand path certificate, ``smap_core.certify.certify_path``)."""

    @property
    def margin(self) -> float:
        """[rad] The margin certified around the whole polyline: the path certificate's
        (``verify="certificate"``), else 0.0 (the map-only verification proves every step's
        segment free and a clearance ``delta`` at the iterates, not a tube)."""
        return float(self.certificate.margin) if self.certificate is not None else 0.0

    @property
    def reason(self) -> str:
        """Alias of ``message``."""
        return self.message


# --------------------------------------------------------------------------- inputs


def make_cost(cost: str | CostFn, joints: tuple[str, ...]) -> CostFn:
    """A cost function ``q -> (value, gradient)`` from a spec string or a callable."""
    n = len(joints)
    if callable(cost):
        def user(q: np.ndarray) -> tuple[float, np.ndarray]:
            value, grad = cost(q)
            grad = np.asarray(grad, dtype=np.float64)
            if grad.shape != (n,) or not np.all(np.isfinite(grad)) or not np.isfinite(value):
                raise SmapError(f"the cost must return (finite value, finite gradient of shape ({n},))")
            return float(value), grad
        return user
    if not isinstance(cost, str) or ":" not in cost:
        raise SmapError(f"cost must be 'joint:I', 'goal:Q' or a callable, got {cost!r}")
    kind, _, arg = cost.partition(":")
    if kind == "joint":
        if arg in joints:
            i = joints.index(arg)
        else:
            try:
                i = int(arg) - 1
            except ValueError:
                raise SmapError(f"cost joint must be a number 1..{n} or one of {', '.join(joints)}, got {arg!r}") from None
            if not 0 <= i < n:
                raise SmapError(f"cost joint:{arg} is out of range: joints are numbered 1..{n}")
        e = np.zeros(n)
        e[i] = 1.0
        return lambda q: (float(q[i]), e)
    if kind == "goal":
        goal = _vector(arg.replace(",", " ").split(), n, "goal")
        return lambda q: (0.5 * float(np.sum((q - goal) ** 2)), q - goal)
    raise SmapError(f"unknown cost kind {kind!r}: expected 'joint:I' or 'goal:Q'")


def _vector(values: Any, n: int, what: str) -> np.ndarray:
    try:
        v = np.asarray([float(x) for x in values] if isinstance(values, list) else values, dtype=np.float64)
    except (TypeError, ValueError):
        raise SmapError(f"{what} must be {n} numbers") from None
    if v.shape != (n,):
        raise SmapError(f"{what} must have shape ({n},), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise SmapError(f"{what} contains NaN or infinite values")
    return v


def make_mask(mask: Any, n: int) -> np.ndarray:
    """(n,) bool from None (all), booleans (n,), or 1-based joint numbers."""
    if mask is None:
        return np.ones(n, dtype=bool)
    arr = np.asarray(mask)
    if arr.dtype == bool:
        if arr.shape != (n,):
            raise SmapError(f"mask of booleans must have shape ({n},), got {arr.shape}")
        return arr.copy()
    out = np.zeros(n, dtype=bool)
    for j in arr.reshape(-1):
        if int(j) != j or not 1 <= int(j) <= n:
            raise SmapError(f"mask joints are numbered 1..{n}, got {j}")
        out[int(j) - 1] = True
    return out


def _check_common(smap: SMap | None, robot: Any, q0: Any, delta: float, beta_min: float, beta_max: float,
                  n: int) -> np.ndarray:
    if robot is not None and smap is not None:
        same = getattr(robot, "matches_digest", lambda d: d == robot.digest)  # any object with a digest
        if smap.robot_digest and not same(smap.robot_digest):
            raise SmapError(f"the map was computed for another robot (digest {smap.robot_digest[:12]}..., "
                            f"robot {robot.digest[:12]}...)")
        if tuple(robot.joint_names) != tuple(smap.joints):
            raise SmapError(f"the map's joints {list(smap.joints)} differ from the robot's {list(robot.joint_names)}")
    q0 = np.asarray(q0, dtype=np.float64)
    if q0.shape != (n,):
        raise SmapError(f"q0 must have shape ({n},), got {q0.shape}")
    if not np.all(np.isfinite(q0)):
        raise SmapError("q0 contains NaN or infinite values")
    if not np.isfinite(delta) or delta < 0:
        raise SmapError(f"delta must be >= 0, got {delta}")
    if not np.isfinite(beta_min) or beta_min <= 0:
        raise SmapError(f"beta_min must be a finite number > 0, got {beta_min}")
    if not np.isfinite(beta_max) or beta_max <= 0:
        raise SmapError(f"beta_max must be a finite number > 0, got {beta_max}")
    if beta_min > beta_max:
        raise SmapError(f"beta_min ({beta_min}) must not exceed beta_max ({beta_max})")
    return q0


def _dets(robot: Any, q: np.ndarray) -> np.ndarray:
    if robot is None or getattr(robot, "singularity", "det") != "det":  # no det of a non-square J* (maps.measure imports this module)
        return np.full(len(q), np.nan)
    return np.asarray(robot.det_generalized_jacobian(q), dtype=np.float64)


def _sigma_mins(robot: Any, q: np.ndarray) -> np.ndarray:
    if robot is None:
        return np.full(len(q), np.nan)
    return np.asarray(robot.sigma_min(q), dtype=np.float64)


def det_sign_changes(robot: Any, path: np.ndarray, samples: int = 64) -> np.ndarray:
    """(k,) bool: det J* changes sign (or vanishes) along each segment of ``path`` (k+1, n).

    Dense float check: ``samples`` points per segment, endpoints included.  A square J*
    only (``SmapError`` for a redundant arm: ``smap_core.maps.measure.crossings`` covers both).
    """
    path = np.asarray(path, dtype=np.float64)
    if len(path) < 2:
        return np.zeros(0, dtype=bool)
    t = np.linspace(0.0, 1.0, samples)[None, :, None]
    pts = path[:-1, None, :] + t * (path[1:] - path[:-1])[:, None, :]
    det = np.asarray(robot.det_generalized_jacobian(pts))
    s = np.sign(det)
    return np.any(s != s[:, :1], axis=1) | np.any(s == 0, axis=1)


# --------------------------------------------------------------------------- planners


def plan(
    smap: SMap | None,
    robot: Any,
    q0: Any,
    *,
    verify: Literal["map", "certificate"] = "map",
    certifier: StepCertifier | None = None,
    away: Callable[[np.ndarray], np.ndarray] | None = None,
    cost: str | CostFn = "joint:3",
    delta: float = 0.03,
    beta_star: float = 0.15,
    beta_min: float = 0.001,
    beta_max: float = 0.25,
    mask: Any = None,
    max_iter: int = 200,
    method: Literal["exact", "sphere"] = "exact",
    gtol: float = 1e-8,
) -> PlanResult:
    """Minimise gamma(q) subject to c_s(q) >= Delta (eq. 23 on the certified clearance) by the paper's procedure.

    c_s is the certified clearance (``SMap.clearance``): d_s (``method``) capped by the
    distance to the search box's faces over the searched joints, h its gradient (the
    inward face normal where a face is nearer than the map).  Each iteration (Section
    IV-C): when c_s(q_k) < beta* + Delta (eq. 24) and the descent
    direction approaches the map or a face, the gradient projected on the plane normal to h(q_k) is
    tried after the full gradient at each beta (so the descent reaches c_s = Delta and then
    slides along the map); the step q* = q_k - beta g_hat (eq. 25) is pushed out by
    delta h(q*) with
    delta = max(0, Delta - min(d_s, f)(q*)) (eq. 26-27, f the signed face distance); beta
    is halved from beta_max until q_{k+1} satisfies c_s >= Delta, stays in the search box
    and joint limits, lowers the cost, and the segment q_k -> q_{k+1} passes the exact
    segment test.  Stops when the
    projected gradient is below ``gtol`` or beta < beta_min.  Only joints in ``mask`` move;
    held coordinates never do.  ``robot`` (or None) gives det J* (square J*) and sigma_min(J*)
    along the iterates.  Nothing here depends on the map's singularity notion: a map of
    ``rank J* < 6`` (a redundant arm) is planned on exactly as one of ``det J* = 0``.
    Bad input (shapes, NaN, Delta < 0, beta_min > beta_max, a start inside the map, a map
    of another robot) raises ``SmapError``.

    ``verify="certificate"`` (``certifier`` required: ``smap_core.certify.plan`` passes the
    path certificate) replaces the map by the on-demand certificate: a step is accepted
    when ``certifier([q_k, q_{k+1}], delta)`` proves every configuration within ``delta`` of
    its segment non-singular; ``smap`` may then be None (the joint limits bound the steps)
    or any map of the robot (a cache of the certifier, and its search box bounds the steps).
    ``away(q) -> (n,)``, a direction away from the singular set (``smap_core.certify.plan``
    gives the float measure's gradient; a heuristic: the certificate decides), lets the
    descent slide along the singular set as eq. 24 does along the map. The result carries
    the joined certificate (``PlanResult.certificate``, ``margin``).
    """
    if verify not in ("map", "certificate"):
        raise SmapError(f"verify must be 'map' or 'certificate', got {verify!r}")
    if verify == "certificate":
        return _plan_certified(smap, robot, q0, certifier, away, cost=cost, delta=delta, beta_min=beta_min,
                               beta_max=beta_max, mask=mask, max_iter=max_iter, gtol=gtol)
    if smap is None:
        raise SmapError("the map-only verification needs a map: give one, or verify with the path certificate")
    n = smap.n
    q = _check_common(smap, robot, q0, delta, beta_min, beta_max, n)
    if not np.isfinite(beta_star) or beta_star < 0:
        raise SmapError(f"beta_star must be >= 0, got {beta_star}")
    if method not in ("exact", "sphere"):
        raise SmapError(f"method must be 'exact' or 'sphere', got {method!r}")
    f = make_cost(cost, smap.joints)
    move = make_mask(mask, n) & ~smap.held
    lo, hi = _bounds(smap, robot)
    d0 = float(smap.distance(q, method))
    if d0 <= 0:
        raise SmapError(f"the start q0 lies inside the map (d_s = {d0:.4g}); choose a start outside it")
    if np.any(q < lo) or np.any(q > hi):
        raise SmapError("q0 lies outside the map's search box or the joint limits")
    iterates, distances, costs, steps = [q], [d0], [f(q)[0]], []
    target = delta + 2.0 * clearance_margin(delta)  # eq. 27 aims past the clearance's rounding margin
    status, message = "max_iter", f"stopped after max_iter = {max_iter} iterations"
    for _ in range(max_iter):
        value, grad = f(q)
        g = np.where(move, grad, 0.0)
        d, h = smap.clearance_and_gradient(q, method)
        h = _unit(np.where(move, h, 0.0))
        directions = [g]
        if d < beta_star + delta and g @ h > 0:  # eq. 24: near the map, slide along it
            directions.append(g - (g @ h) * h)
        norms = [float(np.linalg.norm(v)) for v in directions]
        if norms[0] < gtol:
            status, message = "gradient", f"gradient {norms[0]:.3g} below gtol {gtol:g}"
            break
        beta = beta_max
        accepted = False
        while beta >= beta_min and not accepted:
            # the full gradient first (the push of eq. 26 keeps d_s >= Delta), then the projected one
            for v, nv in zip(directions, norms):
                if nv < gtol:
                    continue
                q_star = q - beta * v / nv  # eq. 25
                cs = smap.certified_clearance(q_star, method)
                hs = cs.gradient
                push = max(0.0, target - min(float(cs.distance), float(cs.face_distance)))  # eq. 27
                q_new = q_star + push * _unit(np.where(move, hs, 0.0))  # eq. 26
                if _feasible(smap, q, q_new, lo, hi, delta, method) and f(q_new)[0] < value:
                    accepted = True
                    break
            if not accepted:
                beta *= 0.5
        if not accepted:
            if norms[-1] < gtol:
                status, message = "gradient", f"projected gradient {norms[-1]:.3g} below gtol {gtol:g}"
            else:
                status, message = "beta_min", f"no feasible step of size >= beta_min = {beta_min:g}"
            break
        q = q_new
        iterates.append(q)
        distances.append(float(smap.distance(q, method)))
        costs.append(f(q)[0])
        steps.append(beta)
    it = np.array(iterates)
    return PlanResult(x=q, iterates=it, distances=np.array(distances), dets=_dets(robot, it),
                      sigma_mins=_sigma_mins(robot, it), costs=np.array(costs), steps=np.array(steps), nit=len(steps),
                      success=status != "max_iter", status=status, message=message, method=method,
                      extra={"delta": delta, "beta_star": beta_star, "beta_min": beta_min, "beta_max": beta_max,
                             "mask": move}, clearances=smap.clearance(it, method))


def _plan_certified(smap: SMap | None, robot: Any, q0: Any, certifier: StepCertifier | None,
                    away: Callable[[np.ndarray], np.ndarray] | None, *, cost: str | CostFn,
                    delta: float, beta_min: float, beta_max: float, mask: Any, max_iter: int, gtol: float) -> PlanResult:
    """``plan`` with every step verified by the path certificate (``verify="certificate"``)."""
    if certifier is None:
        raise SmapError("verify='certificate' needs the path certificate: use smap_core.plan (smap_core.certify.plan)")
    if robot is None:
        raise SmapError("verify='certificate' needs the robot")
    joints = tuple(robot.joint_names)
    n = len(joints)
    q = _check_common(smap, robot, q0, delta, beta_min, beta_max, n)
    if not delta > 0:
        raise SmapError(f"delta must be > 0 for the path certificate (its margin), got {delta}")
    f = make_cost(cost, joints)
    move, lo, hi = _moves_and_bounds(smap, robot, mask, n)
    if np.any(q < lo) or np.any(q > hi):
        raise SmapError("q0 lies outside the joint limits" + (" or the map's search box" if smap is not None else ""))
    first = certifier(np.stack([q, q]), delta)
    if first.verdict != "free":
        raise SmapError(f"the start q0 is not certified at clearance Delta = {delta:g} rad ({first.message}); "
                        "choose a start farther from the singular set or a smaller Delta")
    iterates, costs, steps, certs = [q], [f(q)[0]], [], []
    status, message = "max_iter", f"stopped after max_iter = {max_iter} iterations"
    for _ in range(max_iter):
        value, grad = f(q)
        g = np.where(move, grad, 0.0)
        h = _unit(np.where(move, away(q), 0.0)) if away is not None else np.zeros(n)  # away from the singular set
        directions = [g]
        if g @ h > 0:  # the descent approaches the singular set: also slide along it
            directions.append(g - (g @ h) * h)
        norms = [float(np.linalg.norm(v)) for v in directions]
        if norms[0] < gtol:
            status, message = "gradient", f"gradient {norms[0]:.3g} below gtol {gtol:g}"
            break
        beta, accepted = beta_max, None
        while beta >= beta_min and accepted is None:
            for v, nv in zip(directions, norms):
                if nv < gtol:
                    continue
                q_new = q - beta * v / nv
                if np.any(q_new < lo) or np.any(q_new > hi) or not f(q_new)[0] < value:
                    continue
                c = certifier(np.stack([q, q_new]), delta)
                if c.verdict == "free":
                    accepted = c
                    break
            if accepted is None:
                beta *= 0.5
        if accepted is None:
            status, message = "beta_min", f"no certified step of size >= beta_min = {beta_min:g}"
            break
        q = q_new
        iterates.append(q)
        costs.append(f(q)[0])
        steps.append(beta)
        certs.append(accepted)
    it = np.array(iterates)
    certificate = join_path_certificates(certs, delta) if certs else first
    dist = smap.distance(it) if smap is not None else np.full(len(it), np.nan)
    clear = smap.clearance(it) if smap is not None else np.zeros(0)
    return PlanResult(x=q, iterates=it, distances=np.asarray(dist), dets=_dets(robot, it), sigma_mins=_sigma_mins(robot, it),
                      costs=np.array(costs), steps=np.array(steps), nit=len(steps), success=status != "max_iter",
                      status=status, message=message, method="certificate",
                      extra={"delta": delta, "beta_min": beta_min, "beta_max": beta_max, "mask": move},
                      clearances=clear, certificate=certificate, verify="certificate")


def plan_manipulability(
    robot: Any,
    q0: Any,
    *,
    cost: str | CostFn = "joint:3",
    threshold: float | None = None,
    beta_min: float = 0.001,
    beta_max: float = 0.25,
    mask: Any = None,
    max_iter: int = 200,
    smap: SMap | None = None,
    gtol: float = 1e-8,
) -> PlanResult:
    """The Fig. 4 baseline: the same descent with a *local* constraint m(q) >= threshold.

    m is ``Robot.manipulability``: the paper's |det J*| for a square J*, Yoshikawa's
    ``sqrt(det(J* J*^T))`` for a redundant arm (zero exactly where rank J* < 6).  The step
    q_k - beta g_hat is accepted when the manipulability at its end point is at
    least ``threshold`` (default: 5% of that at q0) and the cost decreases; nothing checks
    the segment, so a step may jump across the singular surface (det J* changes sign;
    see ``det_sign_changes``), or, for a redundant arm, through the map's boxes
    (``smap_core.maps.measure.crossings``).  With ``smap`` the bounds are its search box and
    ``distances`` are its exact distances; else the joint limits and nan.
    """
    joints = tuple(smap.joints) if smap is not None else tuple(robot.joint_names)
    n = len(joints)
    q = _check_common(smap, robot, q0, 0.0, beta_min, beta_max, n)
    f = make_cost(cost, joints)
    move, lo, hi = _moves_and_bounds(smap, robot, mask, n)
    m0 = float(robot.manipulability(q))
    threshold = 0.05 * m0 if threshold is None else float(threshold)
    if not np.isfinite(threshold) or threshold < 0:
        raise SmapError(f"threshold must be >= 0, got {threshold}")
    iterates, costs, steps = [q], [f(q)[0]], []
    status, message = "max_iter", f"stopped after max_iter = {max_iter} iterations"
    for _ in range(max_iter):
        value, grad = f(q)
        g = np.where(move, grad, 0.0)
        gnorm = float(np.linalg.norm(g))
        if gnorm < gtol:
            status, message = "gradient", f"gradient {gnorm:.3g} below gtol {gtol:g}"
            break
        beta = beta_max
        accepted = False
        while beta >= beta_min:
            q_new = q - beta * g / gnorm
            if (np.all(q_new >= lo) and np.all(q_new <= hi) and float(robot.manipulability(q_new)) >= threshold
                    and f(q_new)[0] < value):
                accepted = True
                break
            beta *= 0.5
        if not accepted:
            status, message = "beta_min", f"no feasible step of size >= beta_min = {beta_min:g}"
            break
        q = q_new
        iterates.append(q)
        costs.append(f(q)[0])
        steps.append(beta)
    it = np.array(iterates)
    dist = smap.distance(it) if smap is not None else np.full(len(it), np.nan)
    clear = smap.clearance(it) if smap is not None else np.full(len(it), np.nan)
    return PlanResult(x=q, iterates=it, distances=np.asarray(dist), dets=_dets(robot, it), costs=np.array(costs),
                      sigma_mins=_sigma_mins(robot, it), steps=np.array(steps), nit=len(steps), success=status != "max_iter", status=status,
                      message=message, method="manipulability", extra={"threshold": threshold}, clearances=clear)


@dataclass(frozen=True)
class PlanComparison:
    """The planner beside the manipulability baseline (Fig. 4), as ``compare_plans`` gives it."""

    plan: PlanResult
    """The planner's run (map or certificate verified)."""
    baseline: PlanResult | None
    """The manipulability-constrained baseline, or None (not asked, or no robot: ``note``)."""
    crossings: np.ndarray | None
    """(k,) bool per baseline step: it meets the singular set (float: det J* changes sign along it
    for a square J*; for a redundant arm it meets the map's boxes, exact segment test), or None
    (no baseline, or a redundant arm without a map)."""
    notion: str
    """The singularity notion of the crossings: "det" or "rank" (``smap_core.maps.measure.CROSSING``)."""
    note: str = ""
    """Why the baseline or its crossings are missing; empty otherwise."""

    @property
    def n_crossings(self) -> int:
        """Baseline steps that meet the singular set (0 without crossings)."""
        return 0 if self.crossings is None else int(np.count_nonzero(self.crossings))


def compare_plans(smap: SMap | None, robot: Any, q0: Any, *, baseline: bool = True, threshold: float | None = None,
                  planner: Callable[..., PlanResult] | None = None, **options: Any) -> PlanComparison:
    """Plan, baseline, crossings: the planner from ``q0`` (``planner``, default :func:`plan`;
    ``smap_core.plan`` verifies with the path certificate), the manipulability baseline
    (:func:`plan_manipulability`, the same ``cost``, ``beta_min``, ``beta_max``, ``mask`` and
    ``max_iter``; ``threshold``) and which of its steps meet the singular set. ``options``
    go to the planner. Without a robot (or ``baseline=False``) no baseline is run and
    ``note`` says why.
    """
    run = planner or plan
    res = run(smap, robot, q0, **options)
    notion = str(getattr(robot, "singularity", getattr(smap, "singularity", "det")))
    if not baseline:
        return PlanComparison(res, None, None, notion, "baseline not asked")
    if robot is None:
        return PlanComparison(res, None, None, notion, "the baseline needs the robot")
    shared = {k: options[k] for k in ("cost", "beta_min", "beta_max", "mask", "max_iter", "gtol") if k in options}
    base = plan_manipulability(robot, q0, threshold=threshold, smap=smap, **shared)
    if notion == "det":  # the same check as smap_core.maps.measure.crossings (which imports this module)
        cross = det_sign_changes(robot, base.iterates)
    elif smap is not None:
        path = base.iterates
        cross = (np.asarray(smap.segment_intersects(path[:-1], path[1:]), dtype=bool) if len(path) > 1
                 else np.zeros(0, dtype=bool))
    else:
        return PlanComparison(res, base, None, notion, "a redundant arm's steps are checked against a map: none given")
    return PlanComparison(res, base, cross, notion)


def _unit(v: np.ndarray) -> np.ndarray:
    nrm = float(np.linalg.norm(v))
    return v / nrm if nrm > 0 else v


def _moves_and_bounds(smap: SMap | None, robot: Any, mask: Any, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The joints that move (``mask``, less the map's held ones) and the bounds: the map's
    search box within the joint limits (``_bounds``), or the joint limits without a map."""
    move = make_mask(mask, n)
    if smap is None:
        return move, np.asarray(robot.lower, dtype=float), np.asarray(robot.upper, dtype=float)
    lo, hi = _bounds(smap, robot)
    return move & ~smap.held, lo, hi


def _bounds(smap: SMap, robot: Any) -> tuple[np.ndarray, np.ndarray]:
    """Search box on searched and held axes, intersected with the joint limits."""
    lo = np.where(smap.searched | smap.held, smap.search_lower, -np.inf)
    hi = np.where(smap.searched | smap.held, smap.search_upper, np.inf)
    if robot is not None:
        lo = np.maximum(lo, np.asarray(robot.lower, dtype=float))
        hi = np.minimum(hi, np.asarray(robot.upper, dtype=float))
    return lo, hi


def _feasible(smap: SMap, q: np.ndarray, q_new: np.ndarray, lo: np.ndarray, hi: np.ndarray, delta: float,
              method: str) -> bool:
    """In bounds, certified clearance >= Delta, outside every box, and a segment that meets no box.

    Both ends lie in the (convex) search box, so the whole segment does.
    """
    if np.any(q_new < lo) or np.any(q_new > hi):
        return False
    c = smap.certified_clearance(q_new, method)
    if bool(c.outside) or float(c.value) < delta or float(smap.distance(q_new)) <= 0.0:
        return False
    return not bool(smap.segment_intersects(q, q_new))


# --------------------------------------------------------------------------- guaranteed path


def guaranteed_path(
    smap: SMap,
    q_start: Any,
    q_goal: Any,
    *,
    n_via: int = 8,
    delta: float = 0.03,
    robot: Any = None,
    max_rounds: int = 3,
    maxiter: int = 200,
    samples: int = 400,
    seed: int = 0,
) -> PlanResult:
    """A polyline q_start -> via points -> q_goal whose every segment avoids the map.

    1. The straight segment, when it passes the exact segment test.
    2. ``n_via`` via points started on the straight line, pushed out of the map and
       optimised with SLSQP for the sum of squared segment lengths subject to
       c(v_i) >= Delta (certified clearance, analytic gradient) in the search box; blocked
       segments get a midpoint via point, up to ``max_rounds`` rounds.
    3. Otherwise a roadmap: ``samples`` random points with c >= Delta (doubled twice if
       needed), joined to their nearest neighbours by segments that pass the exact test;
       the shortest path (Dijkstra), shortcut greedily, then optimised as in 2 when the
       optimised polyline still passes.
    Every returned polyline with ``success`` True has passed the exact segment test on
    every segment; else ``status = "no_path"`` and the message says "no path found".
    ``iterates`` holds the polyline.  Unsearched coordinates move linearly along it.
    """
    n = smap.n
    a = _check_common(smap, robot, q_start, delta, 1.0, 1.0, n)
    b = np.asarray(q_goal, dtype=np.float64)
    if b.shape != (n,) or not np.all(np.isfinite(b)):
        raise SmapError(f"q_goal must be {n} finite numbers, got shape {b.shape}")
    held = smap.held
    if np.any(np.abs(a[held] - smap.search_lower[held]) > 1e-9) or np.any(np.abs(b[held] - smap.search_lower[held]) > 1e-9):
        raise SmapError("q_start and q_goal must take the map's held values on held coordinates")
    for name, p in (("q_start", a), ("q_goal", b)):
        if float(smap.distance(p)) <= 0:
            raise SmapError(f"{name} lies inside the map")
    if n_via < 1:
        raise SmapError(f"n_via must be >= 1, got {n_via}")
    lo, hi = _bounds(smap, robot)
    lo = np.where(np.isfinite(lo), lo, np.minimum(a, b))
    hi = np.where(np.isfinite(hi), hi, np.maximum(a, b))
    if np.any(a < lo) or np.any(a > hi) or np.any(b < lo) or np.any(b > hi):
        raise SmapError("q_start and q_goal must lie in the map's search box and the joint limits")

    def finish(path: np.ndarray, status: str, ok: bool, message: str) -> PlanResult:
        path = path.copy()
        unsearched = ~smap.searched & ~held
        if unsearched.any():  # free in the map: move linearly along the polyline
            arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path[:, smap.searched], axis=0), axis=1))]
            t = arc / arc[-1] if arc[-1] > 0 else np.linspace(0, 1, len(path))
            path[:, unsearched] = a[unsearched] + t[:, None] * (b - a)[unsearched]
        return PlanResult(x=path[-1], iterates=path, distances=smap.distance(path), dets=_dets(robot, path),
                          sigma_mins=_sigma_mins(robot, path), costs=np.zeros(len(path)), steps=np.linalg.norm(np.diff(path, axis=0), axis=1),
                          nit=len(path) - 2, success=ok, status=status, message=message, extra={"delta": delta},
                          clearances=smap.clearance(path))

    def passes(path: np.ndarray) -> bool:
        return not bool(np.any(smap.segment_intersects(path[:-1], path[1:])))

    if passes(np.stack([a, b])):
        return finish(np.stack([a, b]), "direct", True, "the straight segment avoids the map")
    path = a + np.linspace(0.0, 1.0, n_via + 2)[:, None] * (b - a)
    for _ in range(max_rounds):
        path = _optimise_vias(smap, path, lo, hi, delta, maxiter, push=True)
        blocked = smap.segment_intersects(path[:-1], path[1:])
        if not blocked.any():
            return finish(path, "refined", True, f"{len(path) - 2} optimised via points; every segment avoids the map")
        mids = 0.5 * (path[:-1] + path[1:])[blocked]
        rows = list(path)
        for j, mid in zip(np.flatnonzero(blocked)[::-1], mids[::-1]):
            rows.insert(int(j) + 1, mid)
        path = np.array(rows)
    rng = np.random.default_rng(seed)
    for count in (samples, 2 * samples, 4 * samples):
        road = _roadmap(smap, a, b, lo, hi, delta, count, rng)
        if road is None:
            continue
        road = _shortcut(smap, road)
        if len(road) > 2:
            smooth = _optimise_vias(smap, road, lo, hi, delta, maxiter, push=False)
            if passes(smooth):
                road = smooth
        if passes(road):
            return finish(road, "refined", True,
                          f"{len(road) - 2} via points from a roadmap; every segment avoids the map")
    return finish(path, "no_path", False, f"no path found (roadmap of up to {4 * samples} samples)")


def _optimise_vias(smap: SMap, path: np.ndarray, lo: np.ndarray, hi: np.ndarray, delta: float, maxiter: int,
                   *, push: bool) -> np.ndarray:
    """SLSQP on the inner points of ``path``: min sum |p_{i+1} - p_i|^2 s.t. c(p_i) >= Delta (certified clearance)."""
    from scipy.optimize import minimize

    a, b = path[0], path[-1]
    inner = path[1:-1].copy()
    free = smap.searched
    if push:  # start feasible-ish: push via points out along h
        for _ in range(20):
            cl = smap.certified_clearance(inner)
            d, h = np.minimum(cl.distance, cl.face_distance), cl.gradient
            short = d < delta * 1.5
            if not short.any():
                break
            inner[short] += ((delta * 1.5 - d[short]) + 1e-3)[:, None] * h[short]
        inner = np.clip(inner, lo, hi)
    k, m = int(free.sum()), len(inner)
    base = inner.copy()

    def unpack(x: np.ndarray) -> np.ndarray:
        full = base.copy()
        full[:, free] = x.reshape(m, k)
        return np.concatenate([a[None], full, b[None]])

    def length(x: np.ndarray) -> tuple[float, np.ndarray]:
        seg = np.diff(unpack(x), axis=0)
        return float(np.sum(seg**2)), (2 * (seg[:-1] - seg[1:]))[:, free].reshape(-1)

    def con(x: np.ndarray) -> np.ndarray:
        return smap.clearance(unpack(x)[1:-1]) - delta

    def con_jac(x: np.ndarray) -> np.ndarray:
        _, h = smap.clearance_and_gradient(unpack(x)[1:-1])
        jac = np.zeros((m, m * k))
        for i in range(m):
            jac[i, i * k:(i + 1) * k] = h[i, free]
        return jac

    bounds = [(lo[j], hi[j]) for _i in range(m) for j in np.flatnonzero(free)]
    res = minimize(length, inner[:, free].reshape(-1), jac=True, method="SLSQP", bounds=bounds,
                   constraints=[{"type": "ineq", "fun": con, "jac": con_jac}],
                   options={"maxiter": maxiter, "ftol": 1e-10})
    out = unpack(res.x)
    out[1:-1] = np.clip(out[1:-1], lo, hi)
    return out


def _roadmap(smap: SMap, a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray, delta: float,
             count: int, rng: np.random.Generator, k: int = 12) -> np.ndarray | None:
    """Shortest roadmap polyline a -> b over random points with c >= Delta, or None."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    free = smap.searched
    pts = np.tile(a, (count, 1))
    pts[:, free] = rng.uniform(lo[free], hi[free], (count, int(free.sum())))
    pts = pts[smap.clearance(pts) >= delta]
    nodes = np.concatenate([a[None], b[None], pts])
    kk = min(k + 1, len(nodes))
    dist, nb = cKDTree(nodes[:, free]).query(nodes[:, free], k=kk)
    i = np.repeat(np.arange(len(nodes)), kk - 1)
    j = nb[:, 1:].reshape(-1)
    w = dist[:, 1:].reshape(-1)
    ok = np.isfinite(w) & (j < len(nodes))
    i, j, w = i[ok], j[ok], w[ok]
    ok = ~smap.segment_intersects(nodes[i], nodes[j])
    graph = coo_matrix((w[ok], (i[ok], j[ok])), shape=(len(nodes), len(nodes))).tocsr()
    dd, pred = dijkstra(graph, directed=False, indices=0, return_predecessors=True)
    if not np.isfinite(dd[1]):
        return None
    route = [1]
    while route[-1] != 0:
        route.append(int(pred[route[-1]]))
    return nodes[route[::-1]]


def _shortcut(smap: SMap, path: np.ndarray) -> np.ndarray:
    """Greedy shortcut: from each kept point, jump to the farthest point reachable by a free segment."""
    out = [0]
    while out[-1] != len(path) - 1:
        i = out[-1]
        later = np.arange(i + 1, len(path))
        free = ~smap.segment_intersects(np.broadcast_to(path[i], (len(later), path.shape[1])), path[later])
        out.append(int(later[np.flatnonzero(free)[-1]]))  # i + 1 is always free (a roadmap edge)
    return path[out]
