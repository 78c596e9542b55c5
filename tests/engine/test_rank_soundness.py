"""Independent soundness check of rank maps (a redundant arm, J* 6x7, singular where rank J* < 6).

The reference is pinocchio's J* (``tests/pin_reference.py``), not smap_core's dynamics:

* rank-deficient configurations, found by least-squares minimisation of ``sigma_min``
  (``|u^T J*|`` with ``u`` the left singular vector of the smallest singular value,
  bounded to the region, scipy's ``least_squares``) from random starts in the region, refined until ``sigma_min < 1e-12 sigma_max``, must all lie
  in the map's boxes (the last joint at any value: the map holds for all of it);
* the certified-free part (points of the region in no box), sampled densely: pinocchio's
  ``sigma_min`` never comes near 0 there.

Plus the engine around it: the map records the notion ``"rank"``, has no status 2 (no
proof of rank loss), is the same for any number of workers, and every rank criterion
(``pr1``, ``pr2``, ``fr``) gives a map that holds the same points.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_same_map
from pin_reference import PinocchioRobot
from scipy.optimize import least_squares

from smap_core.engine.compute import compute_map
from smap_core.engine.request import MapRequest

REQ = MapRequest.from_scenario("spatial7-small")
from smap_core.maps.smap import SINGULARITY


@pytest.fixture(scope="module")
def ref():
    return PinocchioRobot("spatial7")


@pytest.fixture(scope="module")
def rank_map():
    return compute_map(REQ, backend="process")


def _in_map(smap, q: np.ndarray) -> np.ndarray:
    return np.any(np.all((smap.lower[None] <= q[:, None]) & (q[:, None] <= smap.upper[None]), axis=-1), axis=1)


def _rank_deficient(ref: PinocchioRobot, lo: np.ndarray, hi: np.ndarray, starts: int, seed: int) -> np.ndarray:
    """Configurations (q7 held at 0) of the box where pinocchio's sigma_min < 1e-12 sigma_max."""
    rng = np.random.default_rng(seed)
    k = len(lo) - 1

    def residual(x):
        J = ref.generalized_jacobian(np.append(x, 0.0))
        return np.linalg.svd(J)[0][:, -1] @ J  # its norm is sigma_min

    found = []
    for _ in range(starts):
        x0 = rng.uniform(lo[:k], hi[:k])
        x = least_squares(residual, x0, bounds=(lo[:k], hi[:k]), xtol=1e-15, ftol=1e-15, gtol=1e-15).x
        s = np.linalg.svd(ref.generalized_jacobian(np.append(x, 0.0)), compute_uv=False)
        if s[-1] < 1e-12 * s[0] and np.all(x >= lo[:k]) and np.all(x <= hi[:k]):
            found.append(x)
    return np.array(found).reshape(-1, k)


def test_map_records_the_rank_notion(rank_map):
    assert rank_map.singularity == "rank" and SINGULARITY[rank_map.singularity] == "rank J* < 6"
    assert rank_map.criterion == "pr2r"  # the default for a redundant arm
    assert not np.any(rank_map.status == 2)  # no proof of rank loss: no "proven singular"
    assert 0 < len(rank_map) and 0.2 < rank_map.stats["certified_fraction"] < 0.9  # both verdicts occur
    assert rank_map.searched.tolist() == [True] * 6 + [False]


def test_rank_deficient_configurations_lie_in_the_map(rank_map, ref):
    lo, hi = rank_map.search_lower, rank_map.search_upper
    x = _rank_deficient(ref, lo, hi, starts=12, seed=0)
    assert len(x) >= 3, "no rank-deficient configuration found in the region: the test proves nothing"
    for q7 in (0.0, lo[-1], 1.3, hi[-1]):  # the map holds for every value of the last joint
        q = np.column_stack([x, np.full(len(x), q7)])
        inside = _in_map(rank_map, q)
        assert inside.all(), f"{(~inside).sum()} of {len(q)} rank-deficient configurations outside the map, e.g. {q[~inside][0]}"


def test_certified_free_part_has_full_rank(rank_map, ref):
    lo, hi = rank_map.search_lower.copy(), rank_map.search_upper.copy()
    rng = np.random.default_rng(1)
    q = rng.uniform(lo, hi, (3000, len(lo)))
    q[: len(q) // 2, -1] = 0.0  # the evaluated slice, and the rest at any value of the last joint
    free = q[~_in_map(rank_map, q)]
    assert len(free) > 500
    s = np.array([np.linalg.svd(ref.generalized_jacobian(x), compute_uv=False) for x in free])
    assert np.min(s[:, -1] / s[:, 0]) > 1e-5, np.min(s[:, -1])


@pytest.mark.slow
def test_same_rank_map_for_any_number_of_workers(rank_map):
    assert_same_map(rank_map, compute_map(REQ, backend="pool:2"))


def test_prepass_changes_time_not_the_map(rank_map):
    """The rank pre-pass (a sign change of det(J* Q)) only skips boxes ``pr2`` cannot
    certify: without it the map is the same, box for box (on spatial7-small and on a
    region 25 times larger, 101,138 boxes evaluated either way, 5.9 s against 17.2 s)."""
    assert_same_map(compute_map(REQ.replace(prepass=False), backend="process"), rank_map)


@pytest.mark.parametrize("criterion", ["pr1", "fr"])
def test_other_rank_criteria_hold_the_same_points(criterion, rank_map, ref):
    other = compute_map(REQ.replace(criterion=criterion), backend="process")
    assert other.criterion == criterion and other.singularity == "rank"
    x = _rank_deficient(ref, other.search_lower, other.search_upper, starts=6, seed=3)
    assert len(x) and _in_map(other, np.column_stack([x, np.zeros(len(x))])).all()


@pytest.mark.slow
def test_shipped_spatial7_map_holds_rank_deficient_configurations(ref):
    """The shipped map of the whole spatial7 region (data/spatial7.h5), the same two checks."""
    from smap_core.maps.smap import load_map
    from smap_core.resources import shipped

    smap = load_map(shipped("data") / "spatial7.h5")
    assert smap.singularity == "rank" and smap.robot == "spatial7"
    lo, hi = smap.search_lower.copy(), smap.search_upper.copy()
    lo[-1] = hi[-1] = 0.0
    x = _rank_deficient(ref, lo, hi, starts=30, seed=4)
    assert len(x) >= 10
    # brute force per point (the map's index is not the reference here); 206k boxes
    inside = [bool(np.any(np.all((smap.lower <= p) & (p <= smap.upper), axis=1))) for p in np.column_stack([x, np.full(len(x), -2.0)])]
    assert all(inside)
    q = np.random.default_rng(5).uniform(smap.search_lower, smap.search_upper, (4000, 7))
    free = q[~smap.contains(q)]
    assert len(free) > 1000
    s = np.array([np.linalg.svd(ref.generalized_jacobian(v), compute_uv=False) for v in free])
    assert np.min(s[:, -1] / s[:, 0]) > 1e-6


def test_clearance_never_exceeds_the_distance_to_a_rank_deficient_configuration(rank_map, ref):
    """In 7 coordinates (6 searched, the last one free): the certified clearance at a point
    is at most its distance to every rank-deficient configuration found by pinocchio."""
    lo, hi = rank_map.search_lower.copy(), rank_map.search_upper.copy()
    x = _rank_deficient(ref, lo, hi, starts=8, seed=6)
    assert len(x) >= 2
    sing = np.column_stack([x, np.zeros(len(x))])
    q = np.random.default_rng(7).uniform(lo, hi, (2000, 7))
    c = rank_map.clearance(q)
    assert np.any(c > 0)
    gap = np.min(np.linalg.norm((q[:, None, :6] - sing[None, :, :6]), axis=-1), axis=1)  # the last joint is free
    assert np.all(c <= gap + 1e-12)
    # segments towards a rank-deficient configuration are never certified free
    check = rank_map.segment_check(q[:50], np.repeat(sing[:1], 50, axis=0))
    assert not np.any(check.free)


def test_checkpoint_resume_and_refine_keep_the_rank_notion(rank_map, tmp_path):
    from smap_core.engine.refine import refine_map, refine_request

    ck = tmp_path / "c.ckpt"
    first = compute_map(REQ, backend="process", checkpoint=ck)
    again = compute_map(REQ, backend="process", checkpoint=ck, resume=True)
    assert_same_map(first, rank_map)
    assert_same_map(again, rank_map)
    assert again.singularity == "rank"
    path = tmp_path / "m.h5"
    rank_map.save(path)
    from smap_core.maps.smap import load_map

    loaded = load_map(path)
    assert loaded.singularity == "rank" and loaded.subset(np.arange(3)).singularity == "rank"
    around = rank_map.centre[len(rank_map) // 2].copy()
    fine = refine_map(loaded, refine_request(loaded, around, 0.02, 0.015, backend="process"))
    assert fine.singularity == "rank" and fine.criterion == "pr2r" and not np.any(fine.status == 2)


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_dask_local_cluster_gives_the_same_rank_map(rank_map, tmp_path):
    pytest.importorskip("distributed")
    dask = compute_map(REQ, backend="dask:2", checkpoint=tmp_path / "c.ckpt")
    assert_same_map(dask, rank_map)
    assert dask.singularity == "rank"


def test_rooted_rank_criterion_map_is_sound_and_tighter(rank_map, ref):
    """``pr2r`` (``pr2`` with J* in the frame of body 2): rank-deficient configurations lie
    in its map, its certified-free part has full rank by pinocchio, and its map is no larger
    than ``pr2``'s (on spatial7-small both are at the floor: the same volume)."""
    other = compute_map(REQ.replace(criterion="pr2r"), backend="process")
    assert other.criterion == "pr2r" and other.singularity == "rank"
    _assert_sound(other, ref, starts=6, seed=3, samples=2000, min_free=300)

    def volume(m):
        return float(np.prod(np.where(m.searched, m.upper - m.lower, 1.0), axis=1).sum())

    assert volume(other) <= volume(rank_map), (volume(other), volume(rank_map))


def test_whole_arm_scenario_patch_is_sound(ref):
    """``spatial7-full``'s request (its epsilon 0.2 and criterion ``pr3r``) on a patch of its
    joint space around a rank-deficient configuration that pinocchio finds: every
    rank-deficient configuration found in the patch lies in the map, and the map's
    certified-free part has full rank by pinocchio."""
    full = MapRequest.from_scenario("spatial7-full")
    assert full.criterion == "pr3r" and full.epsilon == 0.2
    lo, hi = np.array(full.lower), np.array(full.upper)
    [center] = _rank_deficient(ref, lo, hi, starts=40, seed=11)[:1]  # a singular configuration over the whole arm's limits
    plo = np.append(np.maximum(center - 0.4, lo[:6]), 0.0)
    phi = np.append(np.minimum(center + 0.4, hi[:6]), 0.0)
    smap = compute_map(full.replace(lower=tuple(plo), upper=tuple(phi), initial_splits=6), backend="process")
    assert smap.criterion == "pr3r" and smap.singularity == "rank" and len(smap) > 0
    _assert_sound(smap, ref, starts=8, seed=5, samples=1500, min_free=100)


def _assert_sound(smap, ref: PinocchioRobot, *, starts: int, seed: int, samples: int, min_free: int) -> None:
    """Rank-deficient configurations that pinocchio finds in the map's search box lie in
    the map, and uniform configurations outside it have full rank by pinocchio."""
    x = _rank_deficient(ref, smap.search_lower, smap.search_upper, starts=starts, seed=seed)
    assert len(x) and _in_map(smap, np.column_stack([x, np.zeros(len(x))])).all()
    q = np.random.default_rng(seed + 4).uniform(smap.search_lower, smap.search_upper, (samples, 7))
    free = q[~_in_map(smap, q)]
    assert len(free) > min_free
    s = np.array([np.linalg.svd(ref.generalized_jacobian(v), compute_uv=False) for v in free])
    assert np.min(s[:, -1] / s[:, 0]) > 1e-5
