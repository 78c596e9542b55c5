"""Branch and bound mechanics: bisection, the initial split, storing and merging."""

from __future__ import annotations

import numpy as np
import pytest

from smap_core.engine import certificates, probes, search
from smap_core.engine.boxes import corner_points
from smap_core.engine.compute import compute_map
from smap_core.engine.request import BATCH_SIZE, UNIT_BUDGET, MapRequest
from smap_core.errors import SmapError
from smap_core.engine.search import SearchProblem, bisect, initial_boxes, search_task


def test_bisect_halves_the_widest_searched_side():
    lo = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    hi = np.array([[1.0, 2.0, 5.0], [3.0, 3.0, 0.5]])
    searched = np.array([True, True, False])
    lo2, hi2 = bisect(lo, hi, searched)
    # Box 0: widest searched side is axis 1 (axis 2 is not searched); box 1: tie -> axis 0.
    np.testing.assert_array_equal(hi2[0], [1.0, 1.0, 5.0])
    np.testing.assert_array_equal(lo2[1], [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(hi2[2], [1.5, 3.0, 0.5])
    np.testing.assert_array_equal(lo2[3], [1.5, 0.0, 0.0])


@pytest.mark.parametrize("v", [2, 3, 5])
def test_sample_points_lie_in_their_boxes(v):
    rng = np.random.default_rng(v)
    lo = rng.uniform(-1, 0, (7, 6))
    hi = lo + rng.uniform(0.01, 1, (7, 6))
    hi[:, v:] = lo[:, v:]  # held coordinates
    pts = probes.sample_points(lo, hi)
    expected = 1 + (2**v if v <= probes.CORNER_MAX_AXES else 2 * v)
    assert pts.shape == (7, expected, 6)
    assert np.all((pts >= lo[:, None]) & (pts <= hi[:, None]))
    np.testing.assert_array_equal(pts[:, 0], 0.5 * (lo + hi))
    if v <= probes.CORNER_MAX_AXES:  # every corner exactly once
        corners = {tuple(p) for p in pts[0, 1:]}
        assert len(corners) == 2**v and all(np.all((np.array(c) == lo[0]) | (np.array(c) == hi[0])) for c in corners)


OPTIONS = dict(criterion=certificates.DEFAULT_CRITERION, batch_size=BATCH_SIZE, task_size=16, prepass=True, unit_budget=UNIT_BUDGET,
               attempt_width=np.inf)
"""``SearchProblem``'s options, as ``MapRequest``'s defaults give them."""


def _problem(**kw):
    base = dict(OPTIONS, robot="spatial6", lower=np.array([0.0, -1.0, -0.4, 0.0, 0.5, 0.0]), upper=np.array([0.3, -0.8, -0.3, 0.1, 0.9, 0.0]),
                searched=np.array([True] * 5 + [False]), epsilon=0.02, initial_splits=5, prepass=False)
    base.update(kw)
    return SearchProblem(**base)


def test_initial_boxes_partition_the_search_box():
    p = _problem()
    lo, hi = initial_boxes(p)
    assert lo.shape == (32, 6)
    vol = np.prod((hi - lo)[:, :5], axis=1)
    assert vol.sum() == pytest.approx(np.prod((p.upper - p.lower)[:5]))
    assert np.all(lo[:, 5] == 0.0) and np.all(hi[:, 5] == 0.0)
    # Any sub-range equals the slice of the whole.
    lo2, hi2 = initial_boxes(p, 7, 19)
    np.testing.assert_array_equal(lo2, lo[7:19])
    np.testing.assert_array_equal(hi2, hi[7:19])
    # No two boxes overlap in volume: their centres are distinct grid cells.
    centres = {tuple(np.round(0.5 * (a + b), 12)) for a, b in zip(lo, hi)}
    assert len(centres) == 32


@pytest.fixture
def fake_criterion():
    """A criterion by geometry: regular iff the box misses the plane q0 = 0.137."""

    def plane(model, lo, hi):
        return (hi[:, 0] < 0.137) | (lo[:, 0] > 0.137)

    certificates.CRITERIA["_plane"] = plane
    certificates.CRITERIA["_never"] = lambda model, lo, hi: np.zeros(len(lo), dtype=bool)
    yield
    del certificates.CRITERIA["_plane"], certificates.CRITERIA["_never"]


def test_stored_boxes_cover_the_plane_and_only_meet_it(fake_criterion):
    p = _problem(criterion="_plane")
    results = [search_task(p, t) for t in range(p.n_tasks)]
    lo = np.concatenate([r.lower for r in results])
    hi = np.concatenate([r.upper for r in results])
    assert len(lo) > 0
    assert np.all((lo[:, 0] <= 0.137) & (hi[:, 0] >= 0.137))
    # Points on the plane are covered.
    rng = np.random.default_rng(0)
    q = rng.uniform(p.lower, p.upper, (500, 6))
    q[:, 0] = 0.137
    covered = np.any(np.all((lo[None] <= q[:, None]) & (q[:, None] <= hi[None]), axis=-1), axis=1)
    assert covered.all()
    # Stored leaves are at most epsilon wide along q0 (the plane's normal).
    assert np.all(hi[:, 0] - lo[:, 0] <= p.epsilon)


def test_full_subtrees_merge_into_their_enclosing_box(fake_criterion):
    """When nothing can be proven, every initial box is stored whole (the paper's rule)."""
    p = _problem(criterion="_never")
    results = [search_task(p, t) for t in range(p.n_tasks)]
    lo = np.concatenate([r.lower for r in results])
    hi = np.concatenate([r.upper for r in results])
    ilo, ihi = initial_boxes(p)
    np.testing.assert_array_equal(lo, ilo)
    np.testing.assert_array_equal(hi, ihi)
    assert sum(r.regular_volume for r in results) == 0.0
    assert results[0].evaluated.sum() > p.task_size  # it did bisect down to epsilon first


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(epsilon=0.0), "epsilon must be a positive number"),
        (dict(epsilon=-1.0), "epsilon must be a positive number"),
        (dict(lower=[0.5, -1.0, -0.4, 0.0, 0.5, 0.0]), "inverted"),
        (dict(lower=[np.nan, -1.0, -0.4, 0.0, 0.5, 0.0]), "NaN"),
        (dict(criterion="nope"), "unknown criterion"),
        (dict(attempt_width=0.01), "attempt width must be at least epsilon"),
        (dict(attempt_width=np.nan), "attempt width must be at least epsilon"),
    ],
)
def test_compute_map_bad_input(kwargs, match):
    args = dict(robot="spatial6", lower=[0.0, -1.0, -0.4, 0.0, 0.5, 0.0], upper=[0.3, -0.8, -0.3, 0.1, 0.9, 0.0], epsilon=0.05, initial_splits=2)
    args.update(kwargs)
    with pytest.raises(SmapError, match=match):
        compute_map(MapRequest(**args), backend="process")


def test_unknown_scenario_and_joint(tmp_path):
    with pytest.raises(SmapError, match="unknown scenario"):
        MapRequest.from_scenario("no-such-scenario")
    bad = tmp_path / "bad.toml"
    bad.write_text('[scenario]\nrobot = "spatial6"\nepsilon = 0.1\ninitial_splits = 1\n[search]\npanda_joint3 = [0, 1]\n')
    with pytest.raises(SmapError, match="unknown joint 'panda_joint3'"):
        MapRequest.from_scenario(str(bad))


def test_statuses_are_valid_codes():
    assert (search.UNDECIDED, search.HEURISTIC, search.PROVEN) == (0, 1, 2)


def _planar_problem(**kw):
    base = dict(OPTIONS, robot="planar3", lower=np.array([-0.6, -1.2, -0.5]), upper=np.array([0.4, 0.2, 0.5]),
                searched=np.array([True, True, True]), epsilon=0.05, initial_splits=3, task_size=8)
    base.update(kw)
    return SearchProblem(**base)


def test_child_corner_dets_equal_fresh_evaluations():
    """The inherited and cut-plane corner values are the fresh values, bit for bit."""
    p = _planar_problem()
    ev = search._Evaluator(p)
    lo, hi = initial_boxes(p)
    for _ in range(5):  # several levels: cuts along every axis
        axes = ev.corner_axes(lo, hi)
        assert axes == [0, 1, 2]
        parent = ev.corner_dets(lo, hi, axes)
        children = ev.child_corner_dets(lo, hi, parent, axes)
        lo, hi = bisect(lo, hi, p.searched)
        np.testing.assert_array_equal(children, ev.corner_dets(lo, hi, axes))


def test_corner_reuse_gives_the_same_map_with_fewer_evaluations(monkeypatch):
    p = _planar_problem()
    calls = []
    ev = search._Evaluator(p)
    det = ev.robot.det_generalized_jacobian
    monkeypatch.setattr(ev.robot, "det_generalized_jacobian", lambda q: (calls.append(len(q)), det(q))[1])
    reused = search_task(p, 0, ev)
    n_reused = sum(calls)
    calls.clear()
    monkeypatch.setattr(ev, "corner_axes", lambda lo, hi: None)  # fresh samples at every level
    fresh = search_task(p, 0, ev)
    n_fresh = sum(calls)
    assert len(reused.lower) > 0 and (reused.status == search.PROVEN).any()
    for a, b in ((reused.lower, fresh.lower), (reused.upper, fresh.upper), (reused.status, fresh.status), (reused.evaluated, fresh.evaluated)):
        np.testing.assert_array_equal(a, b)
    assert n_reused < 0.6 * n_fresh


def test_skipping_the_prepass_changes_nothing_but_time(monkeypatch):
    """``ia`` runs without the float pre-pass (``certificates.SKIP_PREPASS``): the same boxes
    and statuses as with it, since the pre-pass only spares boxes no sound criterion can
    prove regular."""
    assert "ia" in certificates.SKIP_PREPASS
    for name, runs in (("ia", False), ("pa2", True)):
        assert search._Evaluator(_problem(criterion=name, prepass=True)).sign_prepass is runs
    kw = dict(robot="planar3", lower=[-1.0, -1.0, -0.6], upper=[1.0, 1.0, 0.6], epsilon=0.06, initial_splits=3,
              search_last=True, criterion="ia")
    skipped = compute_map(MapRequest(**kw), backend="process")
    monkeypatch.setattr(certificates, "SKIP_PREPASS", frozenset())
    with_prepass = compute_map(MapRequest(**kw), backend="process")
    assert len(skipped.lower) > 10 and np.any(skipped.status == 2)
    for a, b in ((skipped.lower, with_prepass.lower), (skipped.upper, with_prepass.upper), (skipped.status, with_prepass.status)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(skipped.stats["boxes_per_level"], with_prepass.stats["boxes_per_level"])


@pytest.mark.parametrize("robot", ["planar3", "spatial6"])
def test_cascade_proves_exactly_what_pj_or_pa_proves(robot):
    """``pc2`` is ``pj2`` then ``pa2`` on what ``pj2`` leaves: it proves a box exactly when
    one of the two (each sound alone) does, on boxes of the widths the search meets."""
    from smap_core.robot.robot import load_robot

    r = load_robot(robot)
    rng = np.random.default_rng(7)
    lo_s, hi_s = (np.array([-1.5, -0.6, -0.7]), np.array([1.5, -0.2, 0.7])) if robot == "planar3" else (
        np.array([0.0, -1.5, -0.42, 0.0, 0.3, 0.0]), np.array([0.7, -0.6, -0.31, 0.15, 1.5, 0.0]))
    searched = hi_s > lo_s
    c = lo_s + (hi_s - lo_s) * rng.random((600, len(lo_s)))
    w = np.where(searched, rng.choice([0.01, 0.025, 0.05, 0.1, 0.2], size=(600, 1)), 0.0)
    lo, hi = c - w / 2, c + w / 2
    pc, pj, pa = (certificates.CRITERIA[k](r.model, lo, hi) for k in ("pc2", "pj2", "pa2"))
    np.testing.assert_array_equal(pc, pj | pa)
    assert 50 < pc.sum() < 600  # the boxes are a mix the criteria prove and fail
    # pc2r: the same cascade on J* in the frame of body 2 (a planar chain keeps the spacecraft's)
    pcr, pjr = (certificates.CRITERIA[k](r.model, lo, hi) for k in ("pc2r", "pj2r"))
    np.testing.assert_array_equal(pcr, pjr | pa)
    np.testing.assert_array_equal(pjr, certificates.pj(r.model, lo, hi, order=2, root=0 if robot == "planar3" else 2))
    if robot == "planar3":
        np.testing.assert_array_equal(pcr, pc)
    else:  # the frame of body 2 proves more of these boxes than the spacecraft's
        assert pjr.sum() > pj.sum()


def test_cascade_map_is_never_larger_than_pa():
    a = compute_map(MapRequest.from_scenario("spatial6-small", criterion="pa2"), backend="process")
    b = compute_map(MapRequest.from_scenario("spatial6-small", criterion="pc2"), backend="process")
    assert b.criterion == "pc2"
    vol = lambda m: float(np.prod((m.upper - m.lower)[:, m.searched], axis=1).sum())  # noqa: E731
    assert vol(b) <= vol(a) * (1 + 1e-12) and len(b.lower) > 0


def test_attempt_width_tries_only_narrow_boxes_and_stores_the_same_sheet(fake_criterion):
    """With ``attempt_width`` the criterion sees no wider box; wider ones are bisected, so
    the stored boxes still cover the plane, and the map is the one of the full search
    wherever the criterion would fail on wide boxes anyway."""
    seen = []

    def plane(model, lo, hi):
        seen.append(np.max((hi - lo)[:, :5], axis=1))
        return (hi[:, 0] < 0.137) | (lo[:, 0] > 0.137)

    certificates.CRITERIA["_plane_seen"] = plane
    try:
        full = _problem(criterion="_plane_seen")
        narrow = _problem(criterion="_plane_seen", attempt_width=0.03)
        a = [search_task(full, t) for t in range(full.n_tasks)]
        assert max(np.max(w) for w in seen) > 0.03
        seen.clear()
        b = [search_task(narrow, t) for t in range(narrow.n_tasks)]
        assert max(np.max(w) for w in seen) <= 0.03
        lo_a, lo_b = np.concatenate([r.lower for r in a]), np.concatenate([r.lower for r in b])
        hi_a, hi_b = np.concatenate([r.upper for r in a]), np.concatenate([r.upper for r in b])
        vol = lambda lo, hi: np.prod((hi - lo)[:, :5], axis=1).sum()  # noqa: E731
        assert vol(lo_b, hi_b) == pytest.approx(vol(lo_a, hi_a), rel=1e-12)  # the plane's boxes, whatever was tried
        assert sum(int(r.evaluated.sum()) for r in b) > sum(int(r.evaluated.sum()) for r in a)  # wide free boxes now bisected
    finally:
        del certificates.CRITERIA["_plane_seen"]


def test_scenario_attempt_width_is_read_and_checked(tmp_path):
    from smap_core.engine.scenario import load_scenario

    assert load_scenario("spatial6-full").attempt_width == pytest.approx(0.38)
    assert load_scenario("spatial6").attempt_width == np.inf
    from smap_core.engine.scenario import SCENARIOS_DIR

    text = (SCENARIOS_DIR / "spatial6-small.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[scenario]", "[scenario]\nattempt_width = 0.001", 1))
    with pytest.raises(SmapError, match="attempt_width must be at least epsilon"):
        load_scenario(bad)


def test_scenario_criterion_is_read_and_checked(tmp_path):
    from smap_core.engine.scenario import SCENARIOS_DIR, load_scenario

    assert load_scenario("spatial6-full").criterion == "pcs3r"
    assert load_scenario("spatial6").criterion == "pj2r"
    assert load_scenario("planar3").criterion is None  # the robot's default
    text = (SCENARIOS_DIR / "spatial6-small.toml").read_text()
    good, bad = tmp_path / "good.toml", tmp_path / "bad.toml"
    good.write_text(text.replace('criterion = "pj2r"', 'criterion = "pa2"', 1))
    assert load_scenario(good).criterion == "pa2"
    bad.write_text(text.replace('criterion = "pj2r"', 'criterion = "pc9"', 1))
    with pytest.raises(SmapError, match="unknown criterion 'pc9'"):
        load_scenario(bad)


@pytest.mark.parametrize("width", [0.003, 0.0157, 0.05])
def test_staged_prepass_gives_the_one_pass_mask_with_fewer_points(width):
    """``staged_sign_change`` decides what ``sign_change_candidates`` decides, on boxes across
    spatial6's sheet, and evaluates fewer points where signs change among the first three."""
    from smap_core.robot.robot import load_robot

    r = load_robot("spatial6")
    rng = np.random.default_rng(11)
    lo_s, hi_s = np.array([0.0, -1.57, -0.42, 0.0, 0.26, 0.0]), np.array([0.78, -0.52, -0.31, 0.16, 1.57, 0.0])
    c = lo_s + (hi_s - lo_s) * rng.random((4000, 6))
    w = np.where(hi_s > lo_s, width, 0.0)
    lo, hi = c - w / 2, c + w / 2
    one_pass = probes.sign_change_candidates(lo, hi, r.det_generalized_jacobian)[0]
    counted = [0]

    def det(q):
        counted[0] += len(q)
        return r.det_generalized_jacobian(q)

    hits = np.zeros(6, dtype=np.int64)
    for _ in range(2):  # the second call starts from the first one's counts
        counted[0] = 0
        np.testing.assert_array_equal(probes.staged_sign_change(lo, hi, det, hits), one_pass)
    assert 0.01 < one_pass.mean() < 0.9  # both outcomes occur
    full = 11 * len(lo)
    assert counted[0] <= full - 7 * int(one_pass.sum() * 0.5)  # most sign changes found among the first three
    assert int(np.argmax(hits)) == 2  # panda_joint4, across which the sheet lies
    # the facing corner: more boxes, each with a sign change among its 32 corners and centre
    more = probes.staged_sign_change(lo, hi, r.det_generalized_jacobian, facing_corner=True)
    assert np.all(more[one_pass]) and np.count_nonzero(more & ~one_pass) > 0
    extra = np.flatnonzero(more & ~one_pass)
    axes = [i for i in range(6) if hi_s[i] > lo_s[i]]
    pts = np.concatenate([0.5 * (lo[extra] + hi[extra])[:, None], corner_points(lo[extra], hi[extra], axes)], axis=1)
    d = r.det_generalized_jacobian(pts.reshape(-1, 6)).reshape(len(extra), -1)
    assert np.all((d.max(axis=1) > 0) & (d.min(axis=1) < 0))
    # the samples it hands on: every sample point's float det J* where it evaluated them all
    samples = np.empty((len(lo), 11))
    np.testing.assert_array_equal(probes.staged_sign_change(lo, hi, r.det_generalized_jacobian, hits, samples=samples), one_pass)
    full_rows = np.all(np.isfinite(samples), axis=1)
    assert np.all(full_rows[~one_pass]) and not np.all(full_rows[one_pass])
    ref = r.det_generalized_jacobian(probes.sample_points(lo, hi).reshape(-1, 6)).reshape(len(lo), 11)
    np.testing.assert_array_equal(samples[full_rows], ref[full_rows])
    assert np.all(np.isnan(samples[~full_rows]))


def test_facing_corner_changes_no_decision_of_the_search():
    """The facing corner spares the criterion boxes it would fail on: the same boxes are
    evaluated, stored and proven with it as without it, on spatial6-small's tasks."""
    problem = MapRequest.from_scenario("spatial6-small").prepare().problem
    with_it, without = search._Evaluator(problem), search._Evaluator(problem)
    without.facing_corner = False
    calls = {id(with_it): 0, id(without): 0}
    for ev in (with_it, without):
        crit = ev.criterion

        def counted(model, lo, hi, crit=crit, key=id(ev)):
            calls[key] += len(lo)
            return crit(model, lo, hi)

        ev.criterion = counted
    for task in range(0, problem.n_tasks, 3):
        a, b = search.search_task(problem, task, with_it), search.search_task(problem, task, without)
        np.testing.assert_array_equal(a.evaluated, b.evaluated)
        np.testing.assert_array_equal(a.lower, b.lower)
        np.testing.assert_array_equal(a.upper, b.upper)
        np.testing.assert_array_equal(a.status, b.status)
        assert a.regular_volume == b.regular_volume
    assert calls[id(with_it)] < 0.9 * calls[id(without)]  # and the criterion ran on fewer boxes
