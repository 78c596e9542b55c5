"""A second, independent search of one task: the engine's former per-task loop, kept as a reference.

The engine searches work units and merges their stored leaves by their paths
(``search.search_unit``, ``search.merge_leaves``); this module searches a whole task breadth
first and merges full subtrees by levels, as the engine did before its work units (at
commit 14e7a74, ``search.search_task``). ``tests/engine/test_frontier.py`` checks that both
give the same boxes, in the same order, with the same statistics.
"""

from __future__ import annotations

import numpy as np

from smap_core.engine.search import SearchProblem, TaskResult, _Evaluator, _volume, bisect, initial_boxes, prove_statuses


def reference_search_task(problem: SearchProblem, task: int, evaluator: _Evaluator | None = None) -> TaskResult:
    """Search the initial boxes of one task level by level, then merge full subtrees by a
    bottom-up pass over the levels (a node is full if stored, or split with both children
    full) and a top-down pass (full nodes whose parent is not full are output)."""
    ev = evaluator or _Evaluator(problem)
    start = task * problem.task_size
    stop = min(start + problem.task_size, problem.n_initial)
    lo, hi = initial_boxes(problem, start, stop)
    total_volume = float(np.sum(_volume(lo, hi, problem.searched)))
    # Per level: boxes, and per box its outcome (0 regular, 1 stored leaf, 2 split) and status.
    levels: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    evaluated = []
    regular_volume = 0.0
    axes = ev.corner_axes(lo, hi) if len(lo) else None
    corners = ev.corner_dets(lo, hi, axes) if axes is not None else None
    while len(lo):
        regular, leaf, status = ev.classify(lo, hi, corners)
        outcome = np.where(regular, 0, np.where(leaf, 1, 2)).astype(np.int8)
        levels.append((lo, hi, outcome, status))
        evaluated.append(len(lo))
        regular_volume += float(np.sum(_volume(lo[regular], hi[regular], problem.searched)))
        split = outcome == 2
        if corners is not None and np.any(split):
            corners = ev.child_corner_dets(lo[split], hi[split], corners[split], axes)
        lo, hi = bisect(lo[split], hi[split], problem.searched) if np.any(split) else (lo[:0], hi[:0])
    # Bottom-up: a node is "full" if stored, or split with both children full.
    full_next = None
    status_next = None
    fulls, statuses = [], []
    for lo_l, hi_l, outcome, status in reversed(levels):
        full = outcome == 1
        st = status.copy()
        split_idx = np.flatnonzero(outcome == 2)
        if split_idx.size:
            both = full_next[0::2] & full_next[1::2]
            full[split_idx] = both
            st[split_idx] = np.maximum(status_next[0::2], status_next[1::2])
        fulls.append(full)
        statuses.append(st)
        full_next, status_next = full, st
    fulls.reverse()
    statuses.reverse()
    # Top-down: output full nodes whose parent is not full.
    out_lo, out_hi, out_st = [], [], []
    parent_full = np.zeros(len(levels[0][0]) if levels else 0, dtype=bool)
    for depth, (lo_l, hi_l, outcome, _) in enumerate(levels):
        keep = fulls[depth] & ~parent_full
        out_lo.append(lo_l[keep])
        out_hi.append(hi_l[keep])
        out_st.append(statuses[depth][keep])
        split_idx = np.flatnonzero(outcome == 2)
        parent_full = np.repeat(fulls[depth][split_idx] | parent_full[split_idx], 2)
    n = len(problem.lower)
    cat = lambda parts, shape, dtype: np.concatenate(parts) if parts else np.zeros(shape, dtype)  # noqa: E731
    lower, upper = cat(out_lo, (0, n), float), cat(out_hi, (0, n), float)
    status = prove_statuses(problem, ev, lower, upper, cat(out_st, (0,), np.uint8).astype(np.uint8))
    return TaskResult(
        task=task,
        lower=lower,
        upper=upper,
        status=status,
        evaluated=np.array(evaluated, dtype=np.int64),
        regular_volume=regular_volume,
        volume=total_volume,
    )
