"""The maps of the scenarios the CI runs are, box for box, those of the engine at 14e7a74.

``data/engine_14e7a74_digests.json`` was written by *that* engine (its per-task driver and
its own merge of full subtrees), with the command in ``engine_digests.py``'s docstring.
Each case is recomputed here through ``MapRequest`` (and, for two cases, the deprecated
keyword call too) and must give the same number of boxes, the same SHA-256 of the boxes and
statuses in map order, the same boxes evaluated and the same certified fraction.
"""

from __future__ import annotations

import json
from pathlib import Path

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


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in CASES])
def test_the_map_is_the_old_engines_box_for_box(name):
    got = digest(compute_map(request_of_case(CASES[name]), backend="process"))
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
