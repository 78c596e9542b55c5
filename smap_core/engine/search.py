"""Branch and bound (paper Section III-C): split, test, bisect, store, merge.

The search box is bisected ``N`` times along its widest searched side into ``2^N``
initial boxes. Each box is tested by a criterion (``smap_core.engine.certificates``); a box not
proven regular is bisected along its widest searched side, unless that side is at most
``epsilon``, in which case it is stored. When every sub-box of a box ends up stored, the
enclosing box is stored instead (the paper's rule), recursively.

The unit of work is a *task*: a fixed, contiguous range of initial boxes, searched
breadth-first in vectorized batches. Subtrees of distinct initial boxes never interact,
and the task ranges depend only on the problem (not on the number of workers), so the
map is the same, box for box, for any number of workers or backend.

Statuses of stored boxes: 0 undecided at epsilon, 1 declared singular by a heuristic
(pruning, ``smap_core.engine.pruning``), 2 proven to contain a singular configuration (a sign
change of ``det J*`` with both signs proven, ``probes.proven_singular``; square ``J*``
only: a redundant arm's rank maps have no status 2). The float pre-pass runs first: a box
where it sees a sign change gets no certification attempt.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from smap_core.engine import certificates as cert
from smap_core.engine import probes
from smap_core.engine.boxes import corner_points, var_axes
from smap_core.engine.pruning import boxes_containing_points
from smap_core.errors import SmapError

UNDECIDED, HEURISTIC, PROVEN = 0, 1, 2


@dataclass(frozen=True, kw_only=True)
class SearchProblem:
    """Everything a worker needs to search a range of initial boxes (picklable).

    Built by ``MapRequest.prepare`` (``smap_core.engine.request``): the options have no
    defaults here, the request's fields are their one source."""

    robot: str
    """Preset name or spec path, loaded in each worker."""
    lower: np.ndarray
    """Evaluation box: the unsearched last joint is held at a point here. Shape: (n,)."""
    upper: np.ndarray
    searched: np.ndarray
    """Coordinates the search bisects. Shape: (n,) bool."""
    epsilon: float
    initial_splits: int
    task_size: int
    """Initial boxes per task (fixed by the problem, not by the workers)."""
    criterion: str
    batch_size: int
    prepass: bool
    cloud: np.ndarray | None = None
    """Heuristic near-singular points (pruning, paper III-D); None for a pure search."""
    prune_volume: float = 0.0
    """Boxes whose searched-volume is below this and contain a cloud point get status 1."""
    unit_budget: int
    """Boxes a work unit evaluates before its open frontier is split into new units."""
    attempt_width: float
    """The criterion is tried only on boxes whose widest searched side is at most this;
    wider ones are bisected untried. Always sound (a box is never called free untried); the
    map can only differ where a wider box would have been proven free. For searches whose
    criterion never proves wide boxes (the whole robot's joint space at epsilon 0.2), it
    spares the attempts that fail anyway. At least ``epsilon``."""

    def __post_init__(self) -> None:
        if self.criterion not in cert.CRITERIA:
            raise SmapError(f"unknown criterion {self.criterion!r}: choose one of {', '.join(cert.CRITERIA)}")
        if not (np.isfinite(self.epsilon) and self.epsilon > 0):
            raise SmapError(f"epsilon must be a positive number of radians, got {self.epsilon!r}")
        if not (self.attempt_width >= self.epsilon):
            raise SmapError(f"attempt width must be at least epsilon ({self.epsilon:g} rad), got {self.attempt_width!r}")
        if int(self.unit_budget) < 1:
            raise SmapError(f"unit budget must be at least 1 box, got {self.unit_budget}")
        if not 0 <= self.initial_splits <= 24:
            raise SmapError(f"initial splits N must be in [0, 24], got {self.initial_splits}")
        lo, hi = np.asarray(self.lower), np.asarray(self.upper)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise SmapError("search bounds must be finite numbers (no NaN)")
        if np.any(lo > hi):
            i = int(np.flatnonzero(lo > hi)[0])
            raise SmapError(f"search bounds inverted at coordinate {i + 1} (counted from 1): lower {lo[i]} > upper {hi[i]}")

    @property
    def n_initial(self) -> int:
        return 2**self.initial_splits

    @property
    def n_tasks(self) -> int:
        return -(-self.n_initial // self.task_size)


def _widest(lo: np.ndarray, hi: np.ndarray, searched: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index and width of the widest searched side (ties: lowest index)."""
    width = np.where(searched, hi - lo, -np.inf)
    axis = np.argmax(width, axis=-1)
    return axis, np.take_along_axis(width, axis[..., None], axis=-1)[..., 0]


def bisect(lo: np.ndarray, hi: np.ndarray, searched: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Halve every box along its widest searched side: box ``i`` -> children ``2i``, ``2i+1``."""
    axis, _ = _widest(lo, hi, searched)
    rows = np.arange(len(lo))
    mid = 0.5 * (lo[rows, axis] + hi[rows, axis])
    lo2, hi2 = np.repeat(lo, 2, axis=0), np.repeat(hi, 2, axis=0)
    hi2[2 * rows, axis] = mid
    lo2[2 * rows + 1, axis] = mid
    return lo2, hi2


def initial_boxes(problem: SearchProblem, start: int = 0, stop: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Initial boxes ``start:stop`` of the ``2^N`` (N bisections of the search box, in order).

    Only the ancestors of the wanted range are bisected: at level ``L`` they are the
    indices ``start >> (N - L)`` to ``(stop - 1) >> (N - L)``.
    """
    N = problem.initial_splits
    stop = problem.n_initial if stop is None else stop
    lo, hi = problem.lower[None].astype(float), problem.upper[None].astype(float)
    a = 0
    for level in range(1, N + 1):
        lo, hi = bisect(lo, hi, problem.searched)  # level-L indices 2a .. 2b-1
        a_next, b_next = start >> (N - level), ((stop - 1) >> (N - level)) + 1
        lo, hi = lo[a_next - 2 * a : b_next - 2 * a], hi[a_next - 2 * a : b_next - 2 * a]
        a = a_next
    return lo, hi


@dataclass
class TaskResult:
    """Boxes stored by one task, in a deterministic order, with its statistics."""

    task: int
    lower: np.ndarray
    upper: np.ndarray
    status: np.ndarray
    evaluated: np.ndarray
    """Boxes evaluated per level below the initial split. Shape: (levels,)."""
    regular_volume: float
    """Volume (searched coordinates) proven regular."""
    volume: float
    """Volume of the task's initial boxes."""


def _volume(lo: np.ndarray, hi: np.ndarray, searched: np.ndarray) -> np.ndarray:
    return np.prod(np.where(searched, hi - lo, 1.0), axis=-1)


class _Evaluator:
    """Classifies batches of boxes: regular / stored leaf (status) / to split."""

    def __init__(self, problem: SearchProblem):
        from smap_core.robot.robot import load_robot

        self.problem = problem
        self.robot = load_robot(problem.robot)
        self.criterion = cert.CRITERIA[problem.criterion]
        self.rank = self.robot.singularity == "rank"
        self.sign_prepass = problem.prepass and problem.criterion not in cert.SKIP_PREPASS
        self.pair_hits = np.zeros(len(problem.lower), dtype=np.int64)
        """Per coordinate: boxes whose centre and two face centres along it changed sign
        (``probes.staged_sign_change`` tries the most frequent axis first)."""
        self.facing_corner = True
        """Whether the pre-pass also samples each box's facing corner (``probes.facing_corners``):
        it changes what the search costs, never what it decides (tested)."""
        # A redundant arm: the sign change of det(J* Q) (probes.rank_sign_change), no corners kept.
        self.rank_prepass = self.sign_prepass and self.rank

    def corner_axes(self, lo: np.ndarray, hi: np.ndarray) -> list[int] | None:
        """The varying coordinates when boxes are sampled at their corners, else None."""
        axes = var_axes(lo, hi)
        return axes if self.sign_prepass and not self.rank and len(axes) <= probes.CORNER_MAX_AXES else None

    def corner_dets(self, lo: np.ndarray, hi: np.ndarray, axes: list[int]) -> np.ndarray:
        """Float ``det J*`` at the ``2^v`` corners of each box. Shape: (B, 2^v)."""
        pts = corner_points(lo, hi, axes)
        return self.robot.det_generalized_jacobian(pts.reshape(-1, lo.shape[-1])).reshape(pts.shape[:2])

    def child_corner_dets(self, lo: np.ndarray, hi: np.ndarray, dets: np.ndarray, axes: list[int]) -> np.ndarray:
        """Corner dets of the children ``bisect(lo, hi)`` from the parents' ``dets`` (B, 2^v).

        A child keeps the parent's corners on its side of the cut; the others lie on the
        cut, shared by the two children: only those ``2^(v-1)`` points per parent are new.
        Every value equals a fresh evaluation (the same points, bit for bit).
        """
        B, C = dets.shape
        lo2, hi2 = bisect(lo, hi, self.problem.searched)
        axis, _ = _widest(lo, hi, self.problem.searched)
        where = np.full(lo.shape[-1], -1)  # coordinate -> corner bit
        where[axes] = np.arange(len(axes))
        b = where[axis]  # (B,) corner bit of each cut
        corner = np.arange(C)
        on_cut = (corner[None, :] >> b[:, None] & 1) == 1  # child 0's corners on the cut (B, C)
        # Child 0's corners on the cut, evaluated once: points from child 0's own bounds.
        c0_lo, c0_hi = lo2[0::2], hi2[0::2]
        pts = corner_points(c0_lo, c0_hi, axes)  # (B, C, n)
        new = self.robot.det_generalized_jacobian(pts[on_cut])
        cut = np.empty((B, C))
        cut[on_cut] = new
        out = np.empty((2 * B, C))
        out[0::2] = np.where(on_cut, cut, dets)
        # Child 1's corner c off the cut side is child 0's corner c | (1 << b) on the cut.
        partner = corner[None, :] | (1 << b[:, None])
        cut_for_1 = np.take_along_axis(cut, partner, axis=1)
        out[1::2] = np.where(on_cut, dets, cut_for_1)
        return out

    def classify(self, lo: np.ndarray, hi: np.ndarray, corner_dets: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """-> (regular, leaf, status) bool/bool/uint8 arrays of shape (B,).

        ``corner_dets`` (B, 2^v): float ``det J*`` at the boxes' corners where the caller
        has them (``child_corner_dets``); the pre-pass then evaluates only the centres.
        """
        p = self.problem
        B = len(lo)
        self.last_samples = None
        """The float ``det J*`` at the boxes' centre and corners where the pre-pass had them
        (``probes.sample_points``' order; NaN rows elsewhere), else None."""
        _, width = _widest(lo, hi, p.searched)
        at_eps = width <= p.epsilon
        status = np.zeros(B, dtype=np.uint8)
        heuristic = np.zeros(B, dtype=bool)
        if p.cloud is not None and p.prune_volume > 0:
            # Pruning (paper III-D) first: near the sheet, where it matters, samples change sign.
            small = _volume(lo, hi, p.searched) <= p.prune_volume
            if np.any(small):
                heuristic[small] = boxes_containing_points(lo[small], hi[small], p.cloud, p.searched)
                status[heuristic] = HEURISTIC
        singular = np.zeros(B, dtype=bool)
        samples = None  # the pre-pass's float det J* at each box's sample points, for a criterion of cert.SAMPLE_AWARE
        if self.sign_prepass:
            # A float sign change means the criterion cannot succeed: skip it (the box is
            # bisected or stored as not proven regular, which is always sound). Whether the
            # stored box provably contains a singularity is decided once, after merging.
            rest = np.flatnonzero(~heuristic)
            if rest.size and self.rank_prepass:
                singular[rest] = probes.rank_sign_change(lo[rest], hi[rest], self.robot.generalized_jacobian)
            elif rest.size and corner_dets is not None:
                dets = np.concatenate([self.robot.det_generalized_jacobian(0.5 * (lo[rest] + hi[rest]))[:, None], corner_dets[rest]], axis=1)
                singular[rest] = (dets.max(axis=1) > 0) & (dets.min(axis=1) < 0)  # as sign_change_candidates
                self.last_samples = np.full((B, dets.shape[1]), np.nan)
                self.last_samples[rest] = dets
            elif rest.size:
                lr, hr = lo[rest], hi[rest]
                v = len(var_axes(lr, hr))
                part = np.empty((rest.size, 1 + 2 * v)) if p.criterion in cert.SAMPLE_AWARE and v > probes.CORNER_MAX_AXES else None
                singular[rest] = probes.staged_sign_change(lr, hr, self.robot.det_generalized_jacobian,
                                                           self.pair_hits, facing_corner=self.facing_corner, samples=part)
                if part is not None:
                    samples = np.full((B, part.shape[1]), np.nan)
                    samples[rest] = part
        regular = np.zeros(B, dtype=bool)
        todo = np.flatnonzero(~singular & ~heuristic & (width <= p.attempt_width))
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            for s in range(0, len(todo), p.batch_size):
                idx = todo[s : s + p.batch_size]
                # A criterion of cert.FINAL_AWARE spends its stronger test on the boxes stored if not proven.
                kw = {"final": at_eps[idx]} if p.criterion in cert.FINAL_AWARE else {}
                if samples is not None:
                    kw["samples"] = samples[idx]
                regular[idx] = self.criterion(self.robot.model, lo[idx], hi[idx], **kw)
        leaf = ~regular & (at_eps | heuristic)
        return regular, leaf, status


def warm(ev: _Evaluator) -> None:
    """Load what ``ev`` runs, once, on one small box at the centre of the search box: the
    criterion's programs and compiled kernels, the float ``det J*`` and the proof of a sign
    (a process that forks its workers after this hands them all of it)."""
    p = ev.problem
    c = (0.5 * (p.lower + p.upper))[None]
    w = np.where(p.searched, 1e-3 * (p.upper - p.lower), 0.0)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        ev.criterion(ev.robot.model, c - w, c + w)
        if ev.robot.singularity == "det":
            ev.robot.det_generalized_jacobian(c)
            probes.point_det_sign(ev.robot.model, c)


def make_evaluator(problem: SearchProblem) -> _Evaluator:
    """The search's evaluator for ``problem`` (it applies pruning first when ``problem.cloud`` is set)."""
    return _Evaluator(problem)


def search_task(problem: SearchProblem, task: int, evaluator: _Evaluator | None = None) -> TaskResult:
    """Search the initial boxes of one task to the end, in this process: its first work unit
    without a budget (``search_unit``), merged and proven (``finish_task``)."""
    ev = evaluator or _Evaluator(problem)
    return finish_task(problem, task, [search_unit(problem, task_unit(problem, task), ev)], ev)


# --- Frontier splitting: bounded work units, merged back box for box ---------------------
#
# A *work unit* is a list of nodes of the bisection tree, all at one depth below the
# initial split, each named by its path: the index of its initial box and ``code``, the
# bits of the bisections taken below it (child ``2c`` / ``2c+1`` of node ``c``). A task's
# first unit holds its initial boxes. A unit is searched breadth-first like a task, but
# stops before a level that would take it past ``unit_budget`` evaluated boxes; the nodes
# of that level (its open frontier) become its child units, in fixed chunks, named by the
# unit's key plus the chunk number. A unit returns its *stored leaves* with their paths.
#
# Whether a node is "full" (every leaf below it stored, so the node is stored instead)
# depends only on the stored leaves: a node is full iff it is a stored leaf, or both its
# children are full (a regular child, or a split child with no stored leaf under it, is
# not). ``merge_leaves`` applies this rule bottom-up to a task's leaves, from any units,
# and orders the result as the unsplit search does (by depth, then initial box, then
# path): the map is the same, box for box, for any budget, any split and any worker.

MAX_DEPTH = 62
"""Bisections below the initial split that a path code (int64) can name."""


@dataclass
class WorkUnit:
    """Nodes of one depth to search, with their paths (picklable; sent to a worker)."""

    task: int
    key: tuple[int, ...]
    """``(task, chunk, chunk, ...)``: the unit's place in the split tree."""
    depth: int
    lower: np.ndarray
    """Shape: (R, n)."""
    upper: np.ndarray
    initial: np.ndarray
    """Index of each node's initial box. Shape: (R,) int64."""
    code: np.ndarray
    """Path below the initial box (``depth`` bits). Shape: (R,) int64."""
    corners: np.ndarray | None = None
    """Float ``det J*`` at the nodes' corners when known (bit for bit a fresh evaluation). Shape: (R, 2^v)."""


@dataclass
class UnitResult:
    """Stored leaves of one unit with their paths, statistics and the child units."""

    task: int
    key: tuple[int, ...]
    lower: np.ndarray
    upper: np.ndarray
    status: np.ndarray
    initial: np.ndarray
    depth: np.ndarray
    code: np.ndarray
    evaluated: np.ndarray
    """Boxes evaluated per depth below the initial split (from depth 0). Shape: (levels,)."""
    regular_volume: float
    children: list[WorkUnit]
    samples: np.ndarray | None = None
    """Float ``det J*`` at each leaf's ``probes.sample_points`` where the search sampled
    its corners (bit for bit a fresh evaluation; NaN where not evaluated), else None
    (``finish_task`` then evaluates them). Shape: (L, 1 + 2^v)."""


def task_unit(problem: SearchProblem, task: int) -> WorkUnit:
    """The first unit of ``task``: its initial boxes, at depth 0."""
    start = task * problem.task_size
    stop = min(start + problem.task_size, problem.n_initial)
    lo, hi = initial_boxes(problem, start, stop)
    return WorkUnit(task, (task,), 0, lo, hi, np.arange(start, stop, dtype=np.int64), np.zeros(stop - start, dtype=np.int64))


def task_volume(problem: SearchProblem, task: int) -> float:
    u = task_unit(problem, task)
    return float(np.sum(_volume(u.lower, u.upper, problem.searched)))


def _chunks(n: int, budget: int) -> list[np.ndarray]:
    """Deterministic split of ``n`` frontier nodes into child units: at least 2 (where
    ``n >= 2``, so the work spreads), at most ``max(1, budget // 8)`` nodes each."""
    per = max(1, budget // 8)
    k = max(min(n, 2), -(-n // per))
    return np.array_split(np.arange(n), k)


def search_unit(problem: SearchProblem, unit: WorkUnit, evaluator: _Evaluator | None = None, budget: int | None = None) -> UnitResult:
    """Search ``unit`` breadth-first until its next level would pass ``budget`` evaluated
    boxes (None: to the end); return its stored leaves and its open frontier as child units."""
    ev = evaluator or _Evaluator(problem)
    lo, hi, initial, code, depth = unit.lower, unit.upper, unit.initial, unit.code, unit.depth
    axes = ev.corner_axes(lo, hi) if len(lo) else None
    corners = None
    if axes is not None:
        corners = unit.corners if unit.corners is not None else ev.corner_dets(lo, hi, axes)
    evaluated = np.zeros(depth, dtype=np.int64).tolist()
    spent = 0
    regular_volume = 0.0
    leaves: list[tuple] = []
    samples: list[np.ndarray] = []  # the leaves' samples, where the search sampled corners
    while len(lo) and (budget is None or spent == 0 or spent + len(lo) <= budget):
        if depth > MAX_DEPTH:
            raise SmapError(f"the search went {MAX_DEPTH} bisections below the initial split: epsilon {problem.epsilon:g} is too small for this box")
        regular, leaf, status = ev.classify(lo, hi, corners)
        evaluated.append(len(lo))
        spent += len(lo)
        regular_volume += float(np.sum(_volume(lo[regular], hi[regular], problem.searched)))
        if np.any(leaf):
            leaves.append((lo[leaf], hi[leaf], status[leaf], initial[leaf], np.full(int(leaf.sum()), depth, np.int64), code[leaf]))
            if corners is not None:
                samples.append(ev.last_samples[leaf] if ev.last_samples is not None else np.full((int(leaf.sum()), 1 + corners.shape[1]), np.nan))
        split = ~regular & ~leaf
        if corners is not None and np.any(split):
            corners = ev.child_corner_dets(lo[split], hi[split], corners[split], axes)
        lo, hi = bisect(lo[split], hi[split], problem.searched) if np.any(split) else (lo[:0], hi[:0])
        initial = np.repeat(initial[split], 2)
        code = (np.repeat(code[split], 2) << 1) | np.tile(np.array([0, 1], np.int64), int(split.sum()))
        depth += 1
    children = []
    if len(lo):
        for i, idx in enumerate(_chunks(len(lo), budget)):
            children.append(WorkUnit(unit.task, unit.key + (i,), depth, lo[idx], hi[idx], initial[idx], code[idx], None if corners is None else corners[idx]))
    n = len(problem.lower)
    cat = lambda k, shape, dtype: np.concatenate([p[k] for p in leaves]) if leaves else np.zeros(shape, dtype)  # noqa: E731
    return UnitResult(
        task=unit.task, key=unit.key,
        lower=cat(0, (0, n), float), upper=cat(1, (0, n), float), status=cat(2, (0,), np.uint8).astype(np.uint8),
        initial=cat(3, (0,), np.int64), depth=cat(4, (0,), np.int64), code=cat(5, (0,), np.int64),
        evaluated=np.array(evaluated, dtype=np.int64), regular_volume=regular_volume, children=children,
        samples=(np.concatenate(samples) if samples else np.zeros((0, 1 + corners.shape[1]))) if corners is not None else None,
    )


def merge_leaves(lower, upper, status, initial, depth, code, samples=None, axes=None) -> tuple[np.ndarray, ...]:
    """The stored boxes of a set of stored leaves: sibling pairs that are both full merge
    into their parent (status: the larger), bottom-up; ordered by depth, initial box, path.

    The parent of siblings ``2c``/``2c+1`` is their union: child 0 keeps the parent's lower
    bound and child 1 its upper bound on the cut axis, so min/max restore it bit for bit.

    ``samples (L, 1 + 2^v)`` (the leaves' float ``det J*`` at their centre and corners over
    the coordinates ``axes``, ``probes.sample_points``' order): also returned, for the
    stored boxes, as a fourth array. A parent's corners are its children's on their sides
    of the cut (the same points); its centre, a new point, is NaN (not evaluated).
    """
    n = lower.shape[-1]
    S = samples.shape[1] if samples is not None else 0
    if not len(lower):
        empty = (np.zeros((0, n)), np.zeros((0, n)), np.zeros(0, np.uint8))
        return (*empty, np.zeros((0, S))) if S else empty
    if samples is None:
        samples = np.zeros((len(lower), 0))
    top = int(depth.max())
    # The leaves grouped by depth, deepest first: one gather, then a slice per level.
    by_depth = np.argsort(top - depth, kind="stable")
    count = np.bincount(depth, minlength=top + 1)
    leaf = [a[by_depth] for a in (lower, upper, status, initial, code, samples)]
    ini_bits = int(initial.max()).bit_length()
    out: list[tuple] = []
    carry = None
    pos = 0
    for d in range(top, -1, -1):
        parts = [a[pos : pos + count[d]] for a in leaf]
        pos += count[d]
        if carry is not None:
            parts = [np.concatenate([a, b]) for a, b in zip(parts, carry)]
        lo, hi, st, ini, c, sm = parts
        if not len(c):  # nothing at this depth, nothing carried up to it
            continue
        # Ordered by initial box, then path: one integer key where it fits (a path has d bits).
        key = (ini << d) | c if ini_bits + d <= 62 else None
        if key is None or np.any(key[1:] < key[:-1]):
            order = np.argsort(key, kind="stable") if key is not None else np.lexsort((c, ini))
            lo, hi, st, ini, c, sm = lo[order], hi[order], st[order], ini[order], c[order], sm[order]
        carry = None
        if d > 0 and len(c) > 1:
            pair = ((c[:-1] & 1) == 0) & (c[1:] == c[:-1] + 1) & (ini[1:] == ini[:-1])
            left = np.flatnonzero(pair)
            if left.size:
                right = left + 1
                carry = [np.minimum(lo[left], lo[right]), np.maximum(hi[left], hi[right]), np.maximum(st[left], st[right]), ini[left], c[left] >> 1,
                         _parent_samples(lo[left], hi[left], hi[right], sm[left], sm[right], axes) if S else sm[left]]
                keep = np.ones(len(c), dtype=bool)
                keep[left] = keep[right] = False
                lo, hi, st, ini, c, sm = lo[keep], hi[keep], st[keep], ini[keep], c[keep], sm[keep]
        out.append((lo, hi, st, sm))
    out.reverse()
    merged = (np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out]), np.concatenate([o[2] for o in out]).astype(np.uint8))
    return (*merged, np.concatenate([o[3] for o in out])) if S else merged


def _parent_samples(lo0: np.ndarray, hi0: np.ndarray, hi1: np.ndarray, s0: np.ndarray, s1: np.ndarray, axes: list[int]) -> np.ndarray:
    """The samples of the parents of siblings 0 (``lo0, hi0``, samples ``s0``) and 1
    (upper bound ``hi1``, samples ``s1``): corner ``c`` of a parent is child 0's where bit
    ``b`` of ``c`` (the cut axis ``axes[b]``) is clear, else child 1's; the centre NaN."""
    cut = hi0[:, axes] != hi1[:, axes]  # (B, v): only the cut axis differs
    b = np.argmax(cut, axis=1)
    corner = np.arange(s0.shape[1] - 1)
    high = ((corner[None, :] >> b[:, None]) & 1) == 1
    out = np.empty_like(s0)
    out[:, 0] = np.nan
    out[:, 1:] = np.where(high, s1[:, 1:], s0[:, 1:])
    return out


def prove_singular(problem: SearchProblem, ev: _Evaluator, lower: np.ndarray, upper: np.ndarray, samples: np.ndarray | None = None) -> np.ndarray:
    """Which of the undecided stored boxes ``lower``/``upper`` provably contain a singular
    configuration (``probes.proven_singular``, or its grid form for a criterion of
    ``cert.GRID_PROOF``). Shape: (B,) bool.

    ``samples``: the boxes' float ``det J*`` at ``probes.sample_points`` where known (NaN
    elsewhere): the same answers, fewer evaluations. Each box's proof is its own, so any
    share of the boxes gets the answers of one call on all."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        if problem.criterion in cert.GRID_PROOF:
            return probes.proven_singular_grid(ev.robot.model, lower, upper, ev.robot.det_generalized_jacobian)
        return probes.proven_singular(ev.robot.model, lower, upper, ev.robot.det_generalized_jacobian, samples=samples)


def boxes_to_prove(problem: SearchProblem, rank: bool, status: np.ndarray) -> np.ndarray:
    """The stored boxes (indices) whose singularity is tried: the undecided ones, where the
    map proves singular boxes at all (with the pre-pass, for a square ``J*``: a rank loss
    has no proof)."""
    if not problem.prepass or rank:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(status == UNDECIDED)


def prove_statuses(problem: SearchProblem, ev: _Evaluator, lower: np.ndarray, upper: np.ndarray, status: np.ndarray,
                   samples: np.ndarray | None = None) -> np.ndarray:
    """Status 2 where an undecided stored box provably contains a singular configuration
    (``prove_singular`` on ``boxes_to_prove``)."""
    status = status.copy()
    undecided = boxes_to_prove(problem, ev.rank, status)
    if undecided.size:
        proven = prove_singular(problem, ev, lower[undecided], upper[undecided], None if samples is None else samples[undecided])
        status[undecided[proven]] = PROVEN
    return status


def merge_units(units: list[UnitResult]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """The stored boxes of a task from all its units' leaves (any split, any order;
    ``merge_leaves``): ``(lower, upper, status, samples)``, the samples where every unit
    sampled its leaves' corners, else None."""
    cat = lambda k: np.concatenate([getattr(u, k) for u in units])  # noqa: E731
    leaves = (cat("lower"), cat("upper"), cat("status"), cat("initial"), cat("depth"), cat("code"))
    axes = var_axes(leaves[0], leaves[1]) if len(leaves[0]) else None
    # A unit has samples only where the search sampled corners (``_Evaluator.corner_axes``).
    if axes is not None and all(u.samples is not None and u.samples.shape[1] == 1 + 2 ** len(axes) for u in units):
        return merge_leaves(*leaves, samples=cat("samples"), axes=axes)
    return (*merge_leaves(*leaves), None)  # units without samples (restored from a checkpoint, or sampled otherwise)


def task_result(problem: SearchProblem, task: int, units: list[UnitResult], lower: np.ndarray, upper: np.ndarray, status: np.ndarray,
                volume: float | None = None) -> TaskResult:
    """The ``TaskResult`` of a task: its stored boxes with their statuses, its units' statistics."""
    levels = max((len(u.evaluated) for u in units), default=0)
    evaluated = np.zeros(levels, dtype=np.int64)
    for u in units:
        evaluated[: len(u.evaluated)] += u.evaluated
    regular = float(sum(u.regular_volume for u in sorted(units, key=lambda u: u.key)))
    return TaskResult(task=task, lower=lower, upper=upper, status=status, evaluated=evaluated, regular_volume=regular,
                      volume=task_volume(problem, task) if volume is None else volume)


def finish_task(problem: SearchProblem, task: int, units: list[UnitResult], ev: _Evaluator, volume: float | None = None) -> TaskResult:
    """The ``TaskResult`` of a task from all its units' results, in this process: merged
    (``merge_units``) and proven (``prove_statuses``). The pool and Dask split the same
    steps: the driver merges, workers prove shares (``schedule.Frontier``)."""
    lower, upper, status, samples = merge_units(units)
    return task_result(problem, task, units, lower, upper, prove_statuses(problem, ev, lower, upper, status, samples), volume)
