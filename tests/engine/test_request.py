"""Requests and backends as values: ``MapRequest``, ``PruneOptions``, ``Backend``; the
deprecated keyword calls; the documented table of options."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_same_map

from smap_core.engine.backend import Backend
from smap_core.engine.compute import build_problem, compute_map
from smap_core.engine.refine import refine_map, refine_request
from smap_core.engine.request import BATCH_SIZE, UNIT_BUDGET, MapRequest, PruneOptions, default_task_size, identity
from smap_core.engine.scenario import load_scenario
from smap_core.errors import SmapError

CONVENTIONS = Path(__file__).resolve().parents[2] / "docs" / "conventions.md"
SMALL = dict(robot="planar3", lower=[-0.5, -0.5, -0.3], upper=[0.5, 0.5, 0.3], epsilon=0.1, initial_splits=2, search_last=True)


def test_from_scenario_takes_the_scenario_and_the_overrides():
    sc = load_scenario("spatial6-full")
    r = MapRequest.from_scenario("spatial6-full")
    assert (r.robot, r.epsilon, r.initial_splits, r.search_last, r.attempt_width, r.scenario) == \
        (sc.robot, sc.epsilon, sc.initial_splits, sc.search_last, sc.attempt_width, "spatial6-full")
    assert r.lower == tuple(sc.lower) and r.upper == tuple(sc.upper)
    assert r.criterion == sc.criterion == "pcs3r" and MapRequest.from_scenario("spatial6").criterion == "pj2r"
    assert MapRequest.from_scenario("planar3").criterion is None  # the default, resolved by prepare()
    o = MapRequest.from_scenario("spatial6-full", epsilon=0.15, criterion="pa2", initial_splits=None)
    assert (o.epsilon, o.criterion, o.initial_splits) == (0.15, "pa2", sc.initial_splits)  # None keeps the scenario's
    assert o == r.replace(epsilon=0.15, criterion="pa2") and hash(o) == hash(r.replace(epsilon=0.15, criterion="pa2"))
    with pytest.raises(TypeError, match="no field 'workers'"):
        MapRequest.from_scenario("planar3", workers=2)


def test_a_request_is_frozen_and_round_trips_through_json():
    r = MapRequest.from_scenario("spatial6-small", prune=PruneOptions(starts=500, volume=1e-6), task_size=4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.epsilon = 1.0  # type: ignore[misc]
    for req in (r, MapRequest(robot="planar3", epsilon=0.05, initial_splits=3), MapRequest.from_scenario("spatial6-full")):
        text = json.dumps(req.to_dict())
        assert MapRequest.from_dict(json.loads(text)) == req
    assert MapRequest.from_scenario("planar3").to_dict()["attempt_width"] is None  # inf, as JSON
    with pytest.raises(SmapError, match="unknown map request field 'workers'"):
        MapRequest.from_dict({**r.to_dict(), "workers": 2})
    with pytest.raises(SmapError, match="incomplete map request"):
        MapRequest.from_dict({"robot": "planar3"})


@pytest.mark.parametrize("change, match", [
    (dict(epsilon=0.0), "epsilon must be a positive number"),
    (dict(epsilon=float("nan")), "epsilon must be a positive number"),
    (dict(initial_splits=25), r"initial splits N must be in \[0, 24\]"),
    (dict(initial_splits=1.5), "initial splits must be an integer"),
    (dict(unit_budget=0), "unit budget must be at least 1"),
    (dict(batch_size=0), "batch size must be at least 1"),
    (dict(task_size=0), "task size must be at least 1"),
    (dict(criterion="nope"), "unknown criterion 'nope'"),
    (dict(attempt_width=0.05), "attempt width must be at least epsilon"),
    (dict(prune="yes"), "prune must be PruneOptions"),
    (dict(lower=["a", 0, 0]), "lower must be numbers"),
])
def test_bad_fields_are_refused_in_one_line(change, match):
    with pytest.raises(SmapError, match=match):
        MapRequest(**{**SMALL, **change})


def test_prepare_resolves_every_default_from_the_robot():
    p = MapRequest.from_scenario("spatial6-small").prepare()
    r = p.request
    assert r.criterion == "pj2r" and r.task_size == default_task_size(r.initial_splits) == 1
    assert MapRequest.from_scenario("spatial7-small").prepare().request.criterion == "pr2r"
    assert all(getattr(r, f.name) is not None for f in dataclasses.fields(r) if f.name != "prune")
    prob = p.problem
    assert (prob.epsilon, prob.criterion, prob.batch_size, prob.unit_budget, prob.task_size) == (r.epsilon, "pj2r", BATCH_SIZE, UNIT_BUDGET, 1)
    # the last joint is held in the problem, and spans its joint range in the map's frame
    assert prob.lower[-1] == prob.upper[-1] and not prob.searched[-1] and not p.frame.search_last
    np.testing.assert_array_equal(p.frame.search_lower[-1], p.frame.robot.lower[-1])
    whole = MapRequest(robot="planar3", epsilon=0.5, initial_splits=1, search_last=True).prepare()
    np.testing.assert_array_equal(whole.frame.search_lower, whole.frame.robot.lower)  # None: the joint limits
    with pytest.raises(SmapError, match=r"lower must have shape \(..., 3\)"):
        MapRequest(**{**SMALL, "lower": [0.0, 0.0]}).prepare()
    with pytest.raises(SmapError, match="redundant arm"):
        MapRequest.from_scenario("spatial7-small", prune=True).prepare()


def test_the_checkpoint_identity_is_the_requests():
    a = MapRequest.from_scenario("spatial6-small")
    ident = a.prepare().identity()
    assert json.loads(json.dumps(ident)) == ident and ident == a.prepare().identity()
    assert ident["scenario"] == "spatial6-small" and ident["criterion"] == "pj2r" and ident["batch_size"] == BATCH_SIZE
    for change, key in ((dict(epsilon=0.05), "epsilon"), (dict(unit_budget=64), "unit_budget"), (dict(prune=True), "prune"),
                        (dict(criterion="pa2"), "criterion")):
        other = a.replace(**change).prepare().identity()
        assert other[key] != ident[key] and {k for k in ident if ident[k] != other[k]} == {key}


@pytest.mark.parametrize("text, want", [
    ("process", Backend("process")),
    ("pool", Backend("pool")),
    ("pool:3", Backend("pool", workers=3)),
    ("dask:2", Backend("dask", workers=2)),
    ("tcp://127.0.0.1:8786", Backend("dask", address="tcp://127.0.0.1:8786")),
])
def test_backend_spellings(text, want):
    assert Backend.parse(text) == want and str(want) == text and Backend.of(text) == want and Backend.of(want) is want


@pytest.mark.parametrize("text, match", [
    ("pool:0", "workers must be at least 1"),
    ("pool:x", "not a number of workers"),
    ("dask", "expected process, pool"),
    ("process:2", "expected process, pool"),
    ("threads", "expected process, pool"),
])
def test_bad_backends_are_refused_in_one_line(text, match):
    with pytest.raises(SmapError, match=match):
        Backend.parse(text)


def test_the_former_backend_spellings():
    assert Backend.from_options(workers=1) == Backend("process")
    assert Backend.from_options(workers=4) == Backend("pool", workers=4)
    assert Backend.from_options() == Backend.of(None) == Backend("pool")
    assert Backend.from_options(dask_local=2) == Backend("dask", workers=2)
    assert Backend.from_options(scheduler="tcp://h:1") == Backend("dask", address="tcp://h:1")
    with pytest.raises(SmapError, match="not both"):
        Backend.from_options(scheduler="tcp://h:1", dask_local=2)
    with pytest.raises(SmapError, match="workers must be at least 1"):
        Backend.from_options(workers=0)
    assert Backend("pool").resolved().kind in ("pool", "process") and Backend("pool", workers=2).resolved() == Backend("pool", workers=2)


def test_the_keyword_call_warns_in_one_line_and_gives_the_same_map():
    new = compute_map(MapRequest(**SMALL), backend="process")
    with pytest.warns(DeprecationWarning) as got:
        old = compute_map(workers=1, **SMALL)
    [w] = [w for w in got if issubclass(w.category, DeprecationWarning)]
    message = str(w.message)
    assert "\n" not in message and "compute_map(MapRequest.from_scenario(" in message and "backend=" in message
    assert w.filename == __file__  # it points at the caller
    assert_same_map(old, new)
    with pytest.warns(DeprecationWarning, match="MapRequest.from_scenario"):
        problem, frame = build_problem(**SMALL)
    assert identity(problem, frame, None, None) == MapRequest(**SMALL).prepare().identity() and frame["search_last"] is True
    with pytest.raises(TypeError, match="field of the request"):
        compute_map(MapRequest(**SMALL), workers=1)
    with pytest.raises(TypeError, match="unexpected keyword argument 'nope'"):
        compute_map("planar3", nope=1)


def test_refine_map_keyword_call_warns_and_gives_the_same_map(coarse_planar_map):
    smap = coarse_planar_map
    q = smap.centre[len(smap) // 2]
    request = refine_request(smap, q, 0.05, 0.02, backend="process")
    assert request.map.robot == smap.robot and request.map.criterion == smap.criterion and request.map.epsilon == 0.02
    new = refine_map(smap, request)
    with pytest.warns(DeprecationWarning, match=r"refine_map\(smap, refine_request\("):
        old = refine_map(smap, around=q, half_width=0.05, epsilon=0.02, workers=1)
    assert_same_map(old, new)
    with pytest.warns(DeprecationWarning, match="compute_kwargs is deprecated"):
        kwargs = request.compute_kwargs
    assert kwargs["workers"] == 1 and kwargs["task_size"] == request.map.task_size
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        assert_same_map(compute_map(**kwargs), compute_map(request.map, backend=request.backend))


def _table(section_start: str) -> dict[str, str]:
    """``field -> default`` of the first markdown table after ``section_start`` in docs/conventions.md."""
    text = CONVENTIONS.read_text()
    rest = text[text.index(section_start):]
    rows = {}
    for line in rest[rest.index("| field | default |"):].splitlines()[2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0].strip("`")] = cells[1]
    return rows


def _default_text(f: dataclasses.Field) -> str:
    if f.default is dataclasses.MISSING:
        return "required"
    d = f.default
    if isinstance(d, float) and math.isinf(d):
        return "`inf`"
    return f"`{json.dumps(d)}`" if isinstance(d, str) else f"`{d!r}`"


@pytest.mark.parametrize("cls, start", [(MapRequest, "## Computation options"), (PruneOptions, "`PruneOptions` (paper III-D")])
def test_the_documented_options_are_the_dataclass_fields(cls, start):
    documented = _table(start)
    fields = {f.name: _default_text(f) for f in dataclasses.fields(cls)}
    assert list(documented) == list(fields), "docs/conventions.md lists other fields than the dataclass"
    for name, default in fields.items():
        assert documented[name] == default, f"{cls.__name__}.{name}: documented {documented[name]}, the dataclass says {default}"
    assert re.search(r"`batch_size` \| `2048`", CONVENTIONS.read_text())
