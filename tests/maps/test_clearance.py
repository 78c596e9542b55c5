"""The certified clearance and the certified segment verdict (smap_core/maps/clearance.py).

The independent check: sign changes of det J* computed with pinocchio (not smap_core's
dynamics) along rays from configurations of the shipped spatial map, most of them near a
face of its search box, bound the distance to the nearest singular configuration; the
certified clearance never exceeds it (the paper's distance does, near the faces).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pin_reference import PinocchioRobot

from smap_core.maps.planner import plan
from smap_core.maps.smap import SMap, load_map, synthetic_map

DATA = Path(__file__).resolve().parents[2] / "data"

# the user's two cases on data/spatial6.h5
SEG_FROM = [-2.401, -0.9279, -0.6664, 0.4761, 0.3374, -0.3875]
SEG_TO = [-2.401, -0.9279, -1.6337, 0.4761, 0.3374, -0.3875]
Q_NEAR_FACE = [0.01, -0.53, -0.32, 0.15, 1.56, 0.0]


@pytest.fixture(scope="module")
def spatial6() -> SMap:
    return load_map(DATA / "spatial6.h5")


@pytest.fixture(scope="module")
def sheet3() -> SMap:
    return synthetic_map(3, epsilon=0.03)


def test_near_a_face_the_clearance_is_capped_and_the_paper_distance_kept(spatial6: SMap) -> None:
    q = np.array(Q_NEAR_FACE)
    c = spatial6.certified_clearance(q)
    assert float(spatial6.distance(q)) == pytest.approx(0.0727, abs=1e-4)  # the paper's quantity, unchanged
    assert float(c.distance) == float(spatial6.distance(q))
    # the search box ends 0.0064 rad away along panda_joint2 (upper -pi/6), nearer still along panda_joint4
    assert spatial6.search_upper[1] - q[1] == pytest.approx(0.0064, abs=1e-4)
    faces = np.minimum(q - spatial6.search_lower, spatial6.search_upper - q)[spatial6.searched]
    assert float(c.value) <= 0.0064
    assert float(c.value) == pytest.approx(faces.min(), abs=1e-9)
    assert float(c.value) <= faces.min()
    assert str(c.bound) == "face" and not bool(c.outside)
    assert spatial6.joints[int(c.face_axis)] == "panda_joint4" and int(c.face_side) == 1
    np.testing.assert_array_equal(c.gradient, -np.eye(6)[2])  # back into the box, away from the upper face


def test_segment_leaving_the_search_box_is_not_free(spatial6: SMap) -> None:
    chk = spatial6.segment_check(SEG_FROM, SEG_TO)
    assert int(chk.hit) == -1  # no box on it: the old verdict "free"
    assert bool(chk.leaves) and not bool(chk.free)
    assert str(chk.verdict) == "leaves the search box"
    assert float(chk.t_leave) == 0.0  # the start already lies outside
    assert spatial6.joints[int(chk.leave_axis)] == "panda_joint1" and int(chk.leave_side) == -1
    # a segment from inside across a face: t and the face are where it crosses
    a = 0.5 * (spatial6.search_lower + spatial6.search_upper)
    a[-1] = 0.0
    b = a.copy()
    b[1] = a[1] + 3 * (spatial6.search_upper[1] - a[1])  # crosses panda_joint2's upper face at t = 1/3
    chk = spatial6.segment_check(a, b)
    assert bool(chk.leaves) and float(chk.t_leave) == pytest.approx(1 / 3)
    assert spatial6.joints[int(chk.leave_axis)] == "panda_joint2" and int(chk.leave_side) == 1
    p = a + float(chk.t_leave) * (b - a)
    assert p[1] == pytest.approx(spatial6.search_upper[1])


def test_segment_check_batches_and_agrees_with_the_box_test(sheet3: SMap) -> None:
    rng = np.random.default_rng(3)
    a = rng.uniform(-0.2, 1.2, (300, 3))
    b = a + rng.normal(0, 0.3, a.shape)
    chk = sheet3.segment_check(a, b)
    np.testing.assert_array_equal(chk.hit, sheet3.segment_hit(a, b))
    inside = lambda p: np.all((p >= 0) & (p <= 1), axis=1)
    np.testing.assert_array_equal(chk.leaves, ~(inside(a) & inside(b)))
    np.testing.assert_array_equal(chk.free, (chk.hit < 0) & inside(a) & inside(b))
    assert chk.leaves.any() and chk.free.any() and (chk.hit >= 0).any()
    # the point at t_leave is on the named face, and the segment is inside before it
    rows = np.flatnonzero(chk.leaves & inside(a))
    assert len(rows) > 10
    for r in rows:
        t, ax, side = chk.t_leave[r], chk.leave_axis[r], chk.leave_side[r]
        p = a[r] + t * (b[r] - a[r])
        assert p[ax] == pytest.approx(1.0 if side > 0 else 0.0, abs=1e-12)
        assert inside((a[r] + 0.999 * t * (b[r] - a[r]))[None])[0]
    assert chk.verdict.shape == (300,)
    two = sheet3.segment_check(a[:6].reshape(2, 3, 3), b[:6].reshape(2, 3, 3))
    assert two.leaves.shape == (2, 3)
    np.testing.assert_array_equal(two.leaves.reshape(-1), chk.leaves[:6])


def test_outside_the_search_box_nothing_is_certified(spatial6: SMap, sheet3: SMap) -> None:
    c = spatial6.certified_clearance(SEG_FROM)
    assert float(c.value) == 0.0 and bool(c.outside) and str(c.bound) == "outside"
    assert float(c.distance) == pytest.approx(2.43, abs=0.01)  # the paper's distance, which certifies nothing here
    q = np.array([[0.5, 0.5, 1.2], [-0.1, 0.5, 0.5], [0.5, 0.5, 0.5]])
    c = sheet3.certified_clearance(q)
    np.testing.assert_array_equal(c.outside, [True, True, False])
    np.testing.assert_array_equal(c.value[:2], 0.0)
    assert not c.certified[:2].any()
    np.testing.assert_array_equal(c.gradient[0], [0, 0, -1])  # back into the box
    np.testing.assert_array_equal(c.gradient[1], [1, 0, 0])


def test_unsearched_and_held_coordinates_do_not_bound_it(spatial6: SMap) -> None:
    q = np.array(Q_NEAR_FACE)
    for last in (-2.8973, 2.8973, 10.0):  # the map holds for every value of the last joint
        q[-1] = last
        c = spatial6.certified_clearance(q)
        assert not bool(c.outside) and int(c.face_axis) != 5
        assert float(c.value) == pytest.approx(0.0058407, abs=1e-6)
    base = synthetic_map(2, epsilon=0.05)
    held = SMap(np.c_[base.lower, np.full(len(base), 0.5)], np.c_[base.upper, np.full(len(base), 0.5)],
                joints=["a", "b", "c"], search_lower=[0, 0, 0.5], search_upper=[1, 1, 0.5])
    c = held.certified_clearance([0.9, 0.5, 0.5])  # on the held value: its zero-width range bounds nothing
    assert not bool(c.outside) and float(c.value) > 0.05
    assert float(c.value) == pytest.approx(min(0.1, float(held.distance([0.9, 0.5, 0.5]))), abs=1e-9)


def test_clearance_inside_a_box_is_zero_and_never_exceeds_either_bound(sheet3: SMap) -> None:
    rng = np.random.default_rng(0)
    q = rng.uniform(0, 1, (2000, 3))
    for method in ("exact", "sphere"):
        c = sheet3.certified_clearance(q, method)
        d = sheet3.distance(q, method)
        face = np.minimum(q, 1 - q).min(axis=1)
        assert np.all(c.value >= 0)
        assert np.all(c.value <= np.maximum(np.minimum(d, face), 0.0))
        assert np.all(c.value >= np.minimum(d, face) - 1e-11)
        assert not c.outside.any()
        np.testing.assert_array_equal(c.nearest, sheet3.nearest(q, method))  # the nearest box of the same query
    inside = sheet3.contains(q)
    assert inside.any()
    np.testing.assert_array_equal(sheet3.clearance(q)[inside], 0.0)
    np.testing.assert_array_equal(sheet3.clearance(q), sheet3.clearance_and_gradient(q)[0])
    assert sheet3.clearance(q.reshape(20, 100, 3)).shape == (20, 100)


@pytest.mark.parametrize("method", ["exact", "sphere"])
def test_gradient_matches_finite_differences(sheet3: SMap, spatial6: SMap, method: str) -> None:
    checked = {"map": 0, "face": 0}
    for smap, seed in ((sheet3, 1), (spatial6, 2)):
        rng = np.random.default_rng(seed)
        lo, hi = smap.search_lower.copy(), smap.search_upper.copy()
        q = rng.uniform(lo, hi, (400, smap.n))
        e = 1e-7
        c = smap.certified_clearance(q, method)
        for i in np.flatnonzero(c.value > 1e-4)[:80]:
            fd = np.zeros(smap.n)
            for j in np.flatnonzero(smap.searched):
                dq = np.zeros(smap.n)
                dq[j] = e
                fd[j] = (smap.clearance(q[i] + dq, method) - smap.clearance(q[i] - dq, method)) / (2 * e)
            if abs(float(c.distance[i]) - float(c.face_distance[i])) < 1e-5:
                continue  # a kink: the two bounds meet
            np.testing.assert_allclose(fd, c.gradient[i], atol=1e-5, err_msg=f"q = {q[i]}")
            checked[str(c.bound[i])] += 1
    assert checked["map"] >= 20 and checked["face"] >= 10, checked


def _first_sign_change(ref: PinocchioRobot, q: np.ndarray, u: np.ndarray, radii: np.ndarray) -> float | None:
    """Upper bound on the distance from q to a singular configuration along the ray q + r u."""
    dets = np.array([ref.det_generalized_jacobian(q + r * u) for r in radii])
    change = np.flatnonzero(np.sign(dets[1:]) != np.sign(dets[0]))
    return float(radii[change[0] + 1]) if len(change) else None


def test_clearance_never_exceeds_the_distance_to_a_pinocchio_singularity(spatial6: SMap) -> None:
    ref = PinocchioRobot("spatial6")
    rng = np.random.default_rng(1)
    lo, hi = spatial6.search_lower.copy(), spatial6.search_upper.copy()
    lo[-1] = hi[-1] = 0.0
    radii = np.linspace(0.0, 0.3, 61)
    found = overstated = 0
    for k in range(300):
        q = rng.uniform(lo, hi)
        if k % 3:  # two of three near a face, the rays leaving through it
            j, s = int(rng.integers(5)), float(rng.choice([-1.0, 1.0]))
            q[j] = hi[j] - rng.uniform(0, 0.03) if s > 0 else lo[j] + rng.uniform(0, 0.03)
        u = np.zeros(6)
        u[:5] = rng.normal(size=5)
        u /= np.linalg.norm(u)
        if k % 3 and u[j] * s < 0:
            u = -u
        d = float(spatial6.distance(q))
        if d <= 0:
            continue
        r = _first_sign_change(ref, q, u, radii)
        if r is None:
            continue
        found += 1
        c = float(spatial6.clearance(q))
        assert c <= r, f"clearance {c} at {q} exceeds the distance {r} to a singularity along {u}"
        overstated += d > r
    assert found >= 30, f"only {found} singular configurations found: the test proves little"
    assert overstated >= 1  # the paper's distance alone would have failed this check


def test_planner_never_leaves_the_search_box(sheet3: SMap) -> None:
    """Costs that pull towards faces: every iterate keeps certified clearance Delta, in the box."""
    rng = np.random.default_rng(7)
    starts = rng.uniform(0.1, 0.9, (60, 3))
    starts = starts[sheet3.clearance(starts) > 0.05][:5]
    assert len(starts) == 5
    delta = 0.03
    stopped_at_face = 0
    for q0 in starts:
        for cost in ("joint:2", "joint:3", "goal:0.9,-0.5,1.5", "goal:1.4,0.5,0.5"):
            res = plan(sheet3, None, q0, cost=cost, delta=delta)
            it = res.iterates
            assert np.all(it >= sheet3.search_lower) and np.all(it <= sheet3.search_upper)
            c = sheet3.certified_clearance(it[1:])
            assert not c.outside.any()
            assert np.all(c.value >= delta), c.value
            np.testing.assert_allclose(res.clearances, sheet3.clearance(it))
            chk = sheet3.segment_check(it[:-1], it[1:])
            assert chk.free.all()
            if len(it) > 1 and str(c.bound[-1]) == "face":
                stopped_at_face += 1
                assert float(c.face_distance[-1]) >= delta
    assert stopped_at_face >= 3  # the face, not the map, stopped those runs


def test_planner_on_the_user_map_stays_delta_inside(spatial6: SMap) -> None:
    q0 = np.array([0.4, -0.8, -0.33, 0.08, 1.2, 0.0])
    assert float(spatial6.clearance(q0)) > 0.01
    res = plan(spatial6, None, q0, cost="joint:3", delta=0.005, max_iter=40)  # panda_joint4 down to its face
    assert res.nit >= 1
    c = spatial6.certified_clearance(res.iterates[1:])
    assert np.all(c.value >= 0.005) and not c.outside.any()
    assert spatial6.segment_check(res.iterates[:-1], res.iterates[1:]).free.all()


def test_guaranteed_path_is_certified_free(sheet3: SMap) -> None:
    from smap_core.maps.planner import guaranteed_path

    half = sheet3.subset(sheet3.centre[:, 1] < 0.5)  # a wall that ends: the way around runs near a face
    a, b = np.array([0.8, 0.2, 0.5]), np.array([0.2, 0.2, 0.5])
    res = guaranteed_path(half, a, b, n_via=6, delta=0.03)
    assert res.success, res.message
    assert half.segment_check(res.iterates[:-1], res.iterates[1:]).free.all()
    assert np.all(half.clearance(res.iterates[1:-1]) >= 0.03 - 1e-6)
    np.testing.assert_allclose(res.clearances, half.clearance(res.iterates))
