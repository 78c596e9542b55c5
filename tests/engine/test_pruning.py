"""Heuristic pruning (paper III-D): exact gradient, point cloud, containment, and the
central property: pruning only adds boxes, so the free space stays proven free."""

from __future__ import annotations

import numpy as np
import pytest

import smap_core
from smap_core.robot import dynamics
from smap_core.engine.compute import compute_map
from smap_core.engine.request import MapRequest, PruneOptions
from smap_core.arith.dual import Dual, adjugate
from smap_core.robot.det_gradient import det_and_gradient
from smap_core.maps.smap import load_map
from smap_core.engine.pruning import CloudOptions, boxes_containing_points, point_cloud, prune_volume_for_levels

REQ = MapRequest.from_scenario("spatial6-small", epsilon=0.05)


@pytest.mark.parametrize("name", ["spatial6", "planar3"])
def test_gradient_is_exact(name):
    robot = smap_core.load_robot(name)
    rng = np.random.default_rng(1)
    q = rng.uniform(robot.lower, robot.upper, (20, robot.n))
    det, grad = det_and_gradient(robot.model, q)
    np.testing.assert_allclose(det, robot.det_generalized_jacobian(q), rtol=1e-9, atol=1e-14)
    h = 1e-6
    fd = np.stack([(robot.det_generalized_jacobian(q + h * e) - robot.det_generalized_jacobian(q - h * e)) / (2 * h) for e in np.eye(robot.n)], axis=-1)
    scale = np.max(np.abs(grad), axis=1, keepdims=True)
    assert np.max(np.abs(fd - grad) / scale) < 1e-6


def test_dual_runs_the_generic_dynamics():
    robot = smap_core.load_robot("spatial6")
    q = np.random.default_rng(2).uniform(robot.lower, robot.upper, (3, 2, robot.n))
    A = dynamics.a_matrix(robot.model, Dual.variables(q))
    np.testing.assert_allclose(A.val, dynamics.a_matrix(robot.model, q), rtol=1e-12, atol=1e-12)
    assert A.tan.shape == (robot.n,) + A.val.shape
    # directional derivative along e_0 against a finite difference
    h = 1e-6
    e = np.eye(robot.n)[0]
    fd = (dynamics.a_matrix(robot.model, q + h * e) - dynamics.a_matrix(robot.model, q - h * e)) / (2 * h)
    np.testing.assert_allclose(A.tan[0], fd, atol=1e-6)


def test_adjugate_at_a_singular_matrix():
    A = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [1.0, 0.0, 1.0]])  # rank 2
    adj = adjugate(A[None])[0]
    np.testing.assert_allclose(A @ adj, np.linalg.det(A) * np.eye(3), atol=1e-12)
    B = np.random.default_rng(3).normal(size=(5, 4, 4))
    np.testing.assert_allclose(adjugate(B), np.linalg.det(B)[:, None, None] * np.linalg.inv(B), rtol=1e-9, atol=1e-12)


def test_boxes_containing_points_matches_brute_force():
    rng = np.random.default_rng(4)
    n = 4
    searched = np.array([True, True, False, True])
    cloud = rng.uniform(0, 1, (500, n))
    lo = rng.uniform(0, 0.9, (300, n))
    hi = lo + rng.uniform(0, 0.2, (300, n))
    lo[:, 2], hi[:, 2] = 5.0, 5.0  # unsearched coordinate: ignored
    cloud[7] = lo[0]  # a point on a corner counts (closed boxes)
    got = boxes_containing_points(lo, hi, cloud, searched)
    ax = np.flatnonzero(searched)
    brute = np.any(np.all((cloud[None, :, ax] >= lo[:, None, ax]) & (cloud[None, :, ax] <= hi[:, None, ax]), axis=2), axis=1)
    np.testing.assert_array_equal(got, brute)
    assert got[0] and got.any() and not got.all()
    assert not boxes_containing_points(lo, hi, cloud[:0], searched).any()


def test_point_cloud_is_near_singular_and_reproducible():
    problem = REQ.prepare().problem
    robot = smap_core.load_robot(problem.robot)
    opts = CloudOptions(starts=4000, seed=5)
    res = point_cloud(robot, problem.lower, problem.upper, opts)
    assert len(res.points) > 100
    assert np.all(res.points >= problem.lower) and np.all(res.points <= problem.upper)
    m = robot.manipulability(res.points)
    assert np.all(m <= res.threshold)
    median = np.median(robot.manipulability(np.random.default_rng(0).uniform(problem.lower, problem.upper, (2000, robot.n))))
    assert np.max(m) < 1e-3 * median
    again = point_cloud(robot, problem.lower, problem.upper, opts)
    np.testing.assert_array_equal(again.points, res.points)


def test_prune_volume_for_levels():
    lo, hi = np.zeros(3), np.array([1.0, 0.5, 0.0])
    searched = np.array([True, True, False])
    # widths 1, 0.5 -> eps 0.25 needs depth 3 (0.5,0.5 -> 0.25,0.5 -> 0.25,0.25) ; volume 0.5 / 2^3
    assert prune_volume_for_levels(lo, hi, searched, 0.25, 0) == pytest.approx(0.5 / 8)
    assert prune_volume_for_levels(lo, hi, searched, 0.25, 1) == pytest.approx(0.5 / 4)
    assert prune_volume_for_levels(lo, hi, searched, 0.25, 10) == pytest.approx(0.5)


def _covered(inner_lo, inner_hi, outer_lo, outer_hi, searched) -> np.ndarray:
    """(M_inner,) bool: each inner box lies inside one outer box (searched coordinates)."""
    ax = np.flatnonzero(searched)
    il, ih, ol, oh = inner_lo[:, ax], inner_hi[:, ax], outer_lo[:, ax], outer_hi[:, ax]
    return np.any(np.all((ol[None] <= il[:, None] + 1e-12) & (ih[:, None] <= oh[None] + 1e-12), axis=2), axis=1)


def test_pruning_only_adds_boxes(tmp_path):
    plain = compute_map(REQ, backend="process")
    pruned = compute_map(REQ.replace(prune=PruneOptions(starts=20_000, levels=1)), backend="process")
    assert (pruned.status == 1).any(), "the pruning heuristic never fired: the test proves nothing"
    assert (plain.status != 1).all()
    assert pruned.stats["boxes_evaluated"] < plain.stats["boxes_evaluated"]
    # every unpruned box lies inside a pruned box: every point outside the pruned map is
    # outside the unpruned map, hence proven regular
    assert _covered(plain.lower, plain.upper, pruned.lower, pruned.upper, plain.searched).all()
    rng = np.random.default_rng(6)
    q = rng.uniform(plain.search_lower, plain.search_upper, (4000, plain.n))
    outside_pruned = pruned.distance(q, method="exact") > 0
    assert not np.any(plain.distance(q[outside_pruned], method="exact") <= 0)
    # the cloud is stored in the map file, so the run is reproducible
    path = tmp_path / "pruned.h5"
    pruned.save(path)
    back = load_map(path)
    np.testing.assert_array_equal(back.cloud, pruned.cloud)
    assert back.cloud.shape[1] == plain.n and len(back.cloud) > 0


def test_bad_prune_options():
    with pytest.raises(ValueError, match="keep"):
        CloudOptions(keep=0.0)
    with pytest.raises(ValueError, match="starts"):
        CloudOptions(starts=0)
