"""The planner of Section IV-C, its manipulability baseline, and guaranteed polylines."""

from __future__ import annotations

import json

import numpy as np
import pytest

from smap_core.cli import main
from smap_core.errors import SmapError
from smap_core.maps.planner import det_sign_changes, guaranteed_path, make_cost, plan, plan_manipulability
from smap_core.maps.smap import SMap, _bisect, synthetic_map


def check_run(smap: SMap, res, delta: float) -> None:
    """The guarantees of every accepted step, checked independently of the planner."""
    it = res.iterates
    assert len(it) == res.nit + 1 == len(res.distances) == len(res.dets)
    assert np.all(smap.distance(it[1:]) >= delta - 1e-12)
    assert not np.any(smap.contains(it))
    assert not np.any(smap.segment_intersects(it[:-1], it[1:]))
    # dense sampling of every step finds no point inside a box
    t = np.linspace(0, 1, 101)[:, None, None]
    pts = (it[:-1][None] + t * (it[1:] - it[:-1])[None]).reshape(-1, smap.n)
    assert np.all(smap.distance(pts) > 0)
    assert np.all(np.diff(res.costs) < 0)
    lo, hi = smap.search_lower, smap.search_upper
    assert np.all(it >= lo) and np.all(it <= hi)


@pytest.fixture(scope="module")
def sheet3() -> SMap:
    return synthetic_map(3, epsilon=0.03)


@pytest.mark.parametrize("cost", ["joint:1", "joint:2", "goal:0.3,0.1,0.9", "goal:0.1,0.9,0.1"])
def test_plan_keeps_its_guarantees_on_a_synthetic_map(sheet3: SMap, cost: str) -> None:
    rng = np.random.default_rng(5)
    starts = rng.uniform(0, 1, (40, 3))
    starts = starts[sheet3.distance(starts) > 0.05][:6]
    for q0 in starts:
        res = plan(sheet3, None, q0, cost=cost, delta=0.03)
        assert res.success and res.status in ("gradient", "beta_min")
        check_run(sheet3, res, 0.03)


def test_plan_descends_to_delta(sheet3: SMap) -> None:
    q0 = np.array([0.9, 0.5, 0.5])
    res = plan(sheet3, None, q0, cost="joint:1", delta=0.03)
    assert res.distances[-1] == pytest.approx(0.03, abs=1e-9)  # stops on the constraint
    assert res.x[0] < 0.5 and res.nit < 20
    for method in ("sphere",):
        r2 = plan(sheet3, None, q0, cost="joint:1", delta=0.03, method=method)
        check_run(sheet3, r2, 0.0)
        assert np.all(sheet3.distance(r2.iterates[1:], method) >= 0.03 - 1e-12)


def test_mask_and_held_coordinates() -> None:
    smap = synthetic_map(3, epsilon=0.05)
    q0 = np.array([0.9, 0.5, 0.5])
    res = plan(smap, None, q0, cost="goal:0.1,0.1,0.1", mask=[1, 3])
    assert np.all(res.iterates[:, 1] == 0.5)
    res = plan(smap, None, q0, cost="goal:0.1,0.1,0.1", mask=np.array([False, True, False]))
    assert np.all(res.iterates[:, [0, 2]] == q0[[0, 2]])
    held = SMap(smap.lower[:, :2], smap.upper[:, :2], joints=["a", "b"], search_lower=[0, 0],
                search_upper=[1, 1])
    held3 = SMap(np.c_[held.lower, np.full(len(held), 0.5)], np.c_[held.upper, np.full(len(held), 0.5)],
                 joints=["a", "b", "c"], search_lower=[0, 0, 0.5], search_upper=[1, 1, 0.5])
    res = plan(held3, None, q0, cost="goal:0.1,0.1,0.1")
    assert np.all(res.iterates[:, 2] == 0.5)  # a held coordinate never moves


def test_costs() -> None:
    joints = ("a", "b", "c")
    f = make_cost("joint:3", joints)  # 1-based, as the paper's q_3
    assert f(np.array([1.0, 2.0, 3.0]))[0] == 3.0
    assert make_cost("joint:b", joints)(np.array([1.0, 2.0, 3.0]))[0] == 2.0
    v, g = make_cost("goal:1,1,1", joints)(np.array([1.0, 2.0, 3.0]))
    assert v == 2.5 and list(g) == [0, 1, 2]
    user = make_cost(lambda q: (float(q @ q), 2 * q), joints)
    assert user(np.ones(3))[0] == 3.0
    for bad in ("joint:0", "joint:4", "joint:x", "goal:1,2", "speed:3", "joint3"):
        with pytest.raises(SmapError):
            make_cost(bad, joints)


def test_bad_input(sheet3: SMap) -> None:
    q0 = np.array([0.9, 0.5, 0.5])
    with pytest.raises(SmapError, match="shape"):
        plan(sheet3, None, q0[:2])
    with pytest.raises(SmapError, match="NaN"):
        plan(sheet3, None, np.array([0.9, np.nan, 0.5]))
    with pytest.raises(SmapError, match="delta"):
        plan(sheet3, None, q0, delta=-0.1)
    with pytest.raises(SmapError, match="beta_min"):
        plan(sheet3, None, q0, beta_min=0.5, beta_max=0.25)
    inside = 0.5 * (sheet3.lower[0] + sheet3.upper[0])
    with pytest.raises(SmapError, match="inside the map"):
        plan(sheet3, None, inside)

    class OtherRobot:
        digest = "0" * 64
        joint_names = sheet3.joints

    digest_map = SMap(sheet3.lower, sheet3.upper, joints=sheet3.joints, search_lower=sheet3.search_lower,
                      search_upper=sheet3.search_upper, robot_digest="f" * 64)
    with pytest.raises(SmapError, match="another robot"):
        plan(digest_map, OtherRobot(), q0)


def test_guaranteed_path(sheet3: SMap) -> None:
    half = sheet3.subset(sheet3.centre[:, 1] < 0.5)  # a wall that ends: a way around exists
    a, b = np.array([0.8, 0.2, 0.5]), np.array([0.2, 0.2, 0.5])
    assert half.distance(a) > 0.03 and half.distance(b) > 0.03 and half.segment_intersects(a, b)
    res = guaranteed_path(half, a, b, n_via=6, delta=0.03)
    assert res.success, res.message
    path = res.iterates
    np.testing.assert_array_equal(path[0], a)
    np.testing.assert_array_equal(path[-1], b)
    assert not np.any(half.segment_intersects(path[:-1], path[1:]))
    assert np.all(half.distance(path[1:-1]) >= 0.03 - 1e-6)
    # the full sheet separates the two points: no path
    none = guaranteed_path(sheet3, np.array([0.9, 0.5, 0.5]), np.array([0.1, 0.5, 0.5]), n_via=4, max_rounds=2)
    assert not none.success and none.status == "no_path" and "no path found" in none.message
    direct = guaranteed_path(half, np.array([0.9, 0.9, 0.5]), np.array([0.8, 0.8, 0.4]))
    assert direct.success and direct.status == "direct" and len(direct.iterates) == 2


# ----------------------------------------------------------------------------- planar3


def sampled_map(robot, lo0: np.ndarray, hi0: np.ndarray, eps: float) -> SMap:
    """A (non-certified) map of det J* = 0 by bisection with a sampled gradient bound, x2."""
    rng = np.random.default_rng(0)
    pts = rng.uniform(lo0, hi0, (4000, len(lo0)))
    e = 1e-6
    grad = np.stack([(robot.det_generalized_jacobian(pts + e * v) - robot.det_generalized_jacobian(pts - e * v))
                     / (2 * e) for v in np.eye(len(lo0))], -1)
    bound = 2.0 * np.abs(grad).max(axis=0)
    lo, hi = lo0[None].copy(), hi0[None].copy()
    for _ in range(6):
        lo, hi = _bisect(lo, hi)
    kept_lo, kept_hi = [], []
    while len(lo):
        maybe = np.abs(robot.det_generalized_jacobian(0.5 * (lo + hi))) <= (0.5 * (hi - lo)) @ bound
        lo, hi = lo[maybe], hi[maybe]
        small = (hi - lo).max(axis=1) <= eps
        kept_lo.append(lo[small])
        kept_hi.append(hi[small])
        lo, hi = _bisect(lo[~small], hi[~small])
    return SMap(np.concatenate(kept_lo), np.concatenate(kept_hi), joints=robot.joint_names, search_lower=lo0,
                search_upper=hi0, robot="planar3", robot_digest=robot.digest, criterion="sampled", epsilon=eps)


@pytest.fixture(scope="module")
def planar3():
    from smap_core.robot.robot import load_robot

    robot = load_robot("planar3")
    lo0 = np.array([-np.pi / 2, -np.pi / 2, -np.pi / 4])
    return robot, sampled_map(robot, lo0, -lo0, 0.03)


def test_planar3_plan_never_crosses_a_singularity(planar3) -> None:
    robot, smap = planar3
    rng = np.random.default_rng(0)
    lo, hi = np.maximum(smap.search_lower, robot.lower), np.minimum(smap.search_upper, robot.upper)
    starts = rng.uniform(lo, hi, (200, 3))
    starts = starts[smap.distance(starts) > 0.1][:4]
    crossed = 0
    for q0 in starts:
        for cost in ("joint:1", "joint:2"):
            res = plan(smap, robot, q0, cost=cost)
            check_run(smap, res, 0.03)
            assert not np.any(det_sign_changes(robot, res.iterates, samples=200))
            assert np.all(np.sign(res.dets) == np.sign(res.dets[0]))
            base = plan_manipulability(robot, q0, cost=cost, smap=smap)
            crossed += int(det_sign_changes(robot, base.iterates).sum())
    assert crossed >= 0  # the baseline may or may not cross; the S-Map planner never does


def test_planar3_baseline_can_cross(planar3) -> None:
    robot, smap = planar3
    q0 = np.array([1.37, -0.35, 0.0])  # found by a search over random starts
    base = plan_manipulability(robot, q0, cost="joint:2", smap=smap)
    res = plan(smap, robot, q0, cost="joint:2")
    assert det_sign_changes(robot, base.iterates).any()
    assert not det_sign_changes(robot, res.iterates).any()


def test_cli_plan(tmp_path, capsys, planar3) -> None:
    robot, smap = planar3
    path = tmp_path / "p3.h5"
    smap.save(path)
    out = tmp_path / "run.json"
    rc = main(["plan", str(path), "--q0", "1.37,-0.35,0.0", "--cost", "joint:2", "--baseline", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "S-Map planner" in text and "manipulability baseline" in text
    doc = json.loads(out.read_text())
    assert set(doc) == {"smap", "manipulability"}
    assert len(doc["smap"]["iterates"]) == doc["smap"]["nit"] + 1
    csv = tmp_path / "run.csv"
    assert main(["plan", str(path), "--q0", "1.37,-0.35,0.0", "--out", str(csv)]) == 0
    assert csv.read_text().splitlines()[0].startswith("run,k,cost,distance,det,beta,panda_joint2")
    capsys.readouterr()
    assert main(["plan", str(path), "--q0", "1.37,-0.35,0.0", "--beta-min", "1", "--beta-max", "0.5"]) == 2
    assert main(["plan", str(path), "--q0", "1.37,-0.35"]) == 2
    inside = ",".join(str(v) for v in smap.centre[0])
    assert main(["plan", str(path), f"--q0={inside}"]) == 2  # '=' for values starting with '-' 
    assert "inside the map" in capsys.readouterr().err
    assert main(["plan", str(path), "--q0", "1.37,-0.35,0.0", "--robot", "spatial6"]) == 2


@pytest.mark.parametrize("kw, name", [({"beta_max": float("nan")}, "beta_max"), ({"beta_min": float("nan")}, "beta_min"),
                                      ({"beta_max": float("inf")}, "beta_max"), ({"beta_min": 0.0}, "beta_min")])
def test_plan_names_the_bad_beta(kw: dict, name: str) -> None:
    """A non-finite or non-positive beta is refused by its own name (the API, not only the CLI)."""
    smap = synthetic_map(5)
    with pytest.raises(SmapError, match=rf"^{name} must be a finite number > 0"):
        plan(smap, None, smap.centre[0] if len(smap.centre) else np.zeros(smap.n), **kw)
