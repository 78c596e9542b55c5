"""The maps of the scenarios the CI runs are, box for box, those of the engine at 14e7a74.

``data/engine_14e7a74_digests.json`` was written by *that* engine (its per-task driver and
its own merge of full subtrees), with the command in ``engine_digests.py``'s docstring.
Each case is recomputed here through ``MapRequest`` (and, for two cases, the deprecated
keyword call too) and must give the same number of boxes, the same SHA-256 of the boxes and
statuses in map order, the same boxes evaluated and the same certified fraction.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import pytest
from engine_digests import CASES, digest, old_call

from smap_core.engine.compute import compute_map
from smap_core.engine.request import MapRequest, PruneOptions

DIGESTS = json.loads((Path(__file__).parent / "data" / "engine_14e7a74_digests.json").read_text())
SLOW = {"planar3", "spatial6"}
"""The cases the CI does not run (the shipped maps' scenarios: 17 s and about 30 s on one core)."""


def request_of_case(kw: dict) -> MapRequest:
    kw = dict(kw)
    if "prune" in kw:
        kw["prune"] = PruneOptions(**kw["prune"])
    scenario = kw.pop("scenario", None)
    return MapRequest.from_scenario(scenario, **kw) if scenario else MapRequest(**kw)


def test_the_digests_are_of_the_old_engine_and_cover_every_case():
    assert DIGESTS["engine"] == "14e7a74"
    assert set(DIGESTS["cases"]) == set(CASES)


@functools.lru_cache(maxsize=None)
def case_map(name: str):
    """The map of ``CASES[name]`` with today's engine (computed once per test process)."""
    return compute_map(request_of_case(CASES[name]), backend="process")


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in CASES])
def test_the_map_is_the_old_engines_box_for_box(name):
    got = digest(case_map(name))
    want = DIGESTS["cases"][name]
    assert got["boxes"] == want["boxes"] and got["boxes_evaluated"] == want["boxes_evaluated"]
    assert got["sha256"] == want["sha256"], f"{name}: the boxes differ from the old engine's"
    assert got["certified_fraction"] == pytest.approx(want["certified_fraction"], rel=1e-12)


@pytest.mark.parametrize("name", ["planar3-0.1", "spatial6-small-pruned"])
def test_the_deprecated_keyword_call_gives_the_same_map(name):
    assert digest(old_call(CASES[name])) == DIGESTS["cases"][name]


@pytest.mark.parametrize("batch_size", [1024, 4096])
def test_the_batch_size_does_not_change_the_map(batch_size):
    """``batch_size`` is 2048 (``request.BATCH_SIZE``); the maps at other sizes are the same."""
    for name in ("planar3-0.1", "spatial6-small"):
        request = request_of_case(CASES[name]).replace(batch_size=batch_size)
        assert digest(compute_map(request, backend="process")) == DIGESTS["cases"][name]


def _covered(lo: np.ndarray, hi: np.ndarray, old_lo: np.ndarray, old_hi: np.ndarray) -> np.ndarray:
    """For each box ``lo[i], hi[i]``: the fraction of its volume inside the union of the
    disjoint boxes ``old_lo, old_hi`` (coordinates with ``lo == hi`` in every box ignored)."""
    axes = np.flatnonzero(np.any(old_hi > old_lo, axis=0))
    lo, hi, old_lo, old_hi = lo[:, axes], hi[:, axes], old_lo[:, axes], old_hi[:, axes]
    order = np.argsort(old_lo[:, 0], kind="stable")
    old_lo, old_hi = old_lo[order], old_hi[order]
    widest = float(np.max(old_hi[:, 0] - old_lo[:, 0]))
    first = np.searchsorted(old_lo[:, 0], lo[:, 0] - widest, side="left")
    last = np.searchsorted(old_lo[:, 0], hi[:, 0], side="right")
    out = np.empty(len(lo))
    for i in range(len(lo)):
        a, b = old_lo[first[i] : last[i]], old_hi[first[i] : last[i]]
        inter = np.clip(np.minimum(b, hi[i]) - np.maximum(a, lo[i]), 0.0, None).prod(axis=1).sum()
        out[i] = inter / np.prod(hi[i] - lo[i])
    return out


def test_covered_counts_the_parts_of_a_box_inside_others():
    old_lo, old_hi = np.array([[0.0, 0.0], [0.5, 0.0]]), np.array([[0.5, 1.0], [1.0, 0.5]])
    got = _covered(np.array([[0.0, 0.0], [0.25, 0.25], [2.0, 2.0]]), np.array([[1.0, 1.0], [0.75, 0.75], [3.0, 3.0]]), old_lo, old_hi)
    assert got == pytest.approx([0.75, 0.75, 0.0])


NEW_DEFAULTS = ["planar3-0.1", "spatial6-small", "spatial6-small-0.05", "spatial7-small", "ur5-spacecraft-small", "planar3", "spatial6"]
"""Cases whose scenario's criterion (or the default) is not the one of 14e7a74 (``pc2r`` /
``pj2r`` / ``pr2r``: ``J*`` in the frame of body 2), or is the same there (planar3: a planar
chain keeps the spacecraft's frame, so ``pc2r`` is ``pc2``)."""


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in NEW_DEFAULTS])
def test_the_default_criterions_map_lies_inside_the_old_engines(name):
    """The map of today's criterion for the case is never larger than 14e7a74's: every box
    of it lies inside the union of the old map's boxes (so its volume is at most theirs),
    and a planar chain's map is the old one box for box."""
    kw = {k: v for k, v in CASES[name].items() if k != "criterion"}
    new = compute_map(request_of_case(kw), backend="process")
    old = case_map(name)
    assert digest(old) == DIGESTS["cases"][name]  # the old engine's map, box for box
    assert new.stats["criterion"] != CASES[name]["criterion"] or name.startswith("planar3")
    if name.startswith("planar3"):
        assert digest(new) == digest(old)
        return
    covered = _covered(new.lower, new.upper, old.lower, old.upper)
    assert np.all(covered > 1 - 1e-9), f"{name}: {np.sum(covered <= 1 - 1e-9)} boxes reach outside the old map"
    assert new.stats["certified_fraction"] >= old.stats["certified_fraction"] - 1e-12
