"""Box minus box and the merge of a refinement (smap_core.maps.merge): coverage, volumes, statuses."""

from __future__ import annotations

import json

import numpy as np
import pytest

from smap_core.errors import SmapError
from smap_core.maps.merge import box_minus_box, merge_refinement, refinements
from smap_core.maps.smap import SMap, load_map, synthetic_map


def _random_boxes(rng, m, n):
    a, b = rng.uniform(-1, 1, (m, n)), rng.uniform(-1, 1, (m, n))
    return np.minimum(a, b), np.maximum(a, b)


def _inside(p, lo, hi):
    """(P, K) bool: point p in closed box k."""
    return np.all((lo[None] <= p[:, None]) & (p[:, None] <= hi[None]), axis=-1)


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_box_minus_box_covers_exactly_the_outside_part(n):
    rng = np.random.default_rng(n)
    for trial in range(12):
        lo, hi = _random_boxes(rng, 20, n)
        clo, chi = _random_boxes(rng, 1, n)
        clo, chi = clo[0], chi[0]
        pl, pu, src, clipped = box_minus_box(lo, hi, clo, chi)
        assert np.all(pl <= pu)
        for k in range(len(lo)):
            mine = src == k
            pts = rng.uniform(lo[k], hi[k], (400, n))
            in_cut = np.all((clo <= pts) & (pts <= chi), axis=1)
            in_piece = _inside(pts, pl[mine], pu[mine]).any(axis=1) if mine.any() else np.zeros(len(pts), bool)
            assert np.all(in_cut | in_piece), "a point of the box is in neither the cut nor a piece"
            strict_cut = np.all((clo < pts) & (pts < chi), axis=1)
            assert not np.any(strict_cut & in_piece & clipped[mine].all()), "a piece reaches into the cut's interior"
            # pieces lie in the box, and their volumes add up to the box minus the overlap
            assert np.all(pl[mine] >= lo[k]) and np.all(pu[mine] <= hi[k])
            ov = np.prod(np.clip(np.minimum(hi[k], chi) - np.maximum(lo[k], clo), 0, None))
            vol = np.prod(hi[k] - lo[k])
            got = np.prod(pu[mine] - pl[mine], axis=1).sum()
            if clipped[mine].any():
                assert got == pytest.approx(vol - ov, rel=1e-9, abs=1e-12)
                assert mine.sum() <= 2 * n
            else:
                assert mine.sum() == (0 if ov == pytest.approx(vol) and ov > 0 else 1)


def test_box_minus_box_cases():
    lo, hi = np.array([[0.0, 0.0], [2.0, 2.0], [0.2, 0.2], [1.0, 0.0]]), np.array([[1.0, 1.0], [3.0, 3.0], [0.4, 0.4], [2.0, 1.0]])
    pl, pu, src, clipped = box_minus_box(lo, hi, np.array([0.0, 0.0]), np.array([1.0, 1.0]))
    assert 2 not in src  # inside the cut: gone
    assert set(src[~clipped]) == {1, 3}  # outside, or touching a face only: whole
    assert not clipped.any()
    pl, pu, src, clipped = box_minus_box(lo[:1], hi[:1], np.array([0.25, 0.25]), np.array([0.75, 0.75]))
    assert len(pl) == 4 and clipped.all()
    assert np.prod(pu - pl, axis=1).sum() == pytest.approx(1 - 0.25)


def _map_with(lo, hi, status, **kw):
    return SMap(lo, hi, status, joints=("a", "b", "c"), search_lower=np.zeros(3), search_upper=np.ones(3),
                robot="synthetic", criterion="synthetic", epsilon=0.5, **kw)


def test_merge_statuses_and_provenance(tmp_path):
    coarse = _map_with(np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.5], [0.0, 0.5, 0.0]]),
                       np.array([[0.5, 0.5, 0.5], [1.0, 1.0, 1.0], [0.5, 1.0, 0.5]]), np.array([2, 2, 1]))
    slo, shi = np.array([0.25, 0.25, 0.25]), np.array([0.75, 0.75, 0.75])
    fine = SMap(np.array([[0.4, 0.4, 0.4]]), np.array([[0.5, 0.5, 0.5]]), np.array([2]), joints=("a", "b", "c"),
                search_lower=slo, search_upper=shi, robot="synthetic", criterion="synthetic", epsilon=0.1)
    merged = merge_refinement(coarse, fine, slo, shi, record={"half_width": 0.25})
    inside = np.all((merged.lower >= slo) & (merged.upper <= shi), axis=1)
    # in the sub-box: the fine box only, with its status
    assert inside.sum() == 1 and merged.status[inside][0] == 2
    # clipped pieces of proven boxes drop to undecided, of the heuristic box stay heuristic
    assert set(merged.status[~inside].tolist()) == {0, 1}
    rec = refinements(merged)
    assert len(rec) == 1 and rec[0]["epsilon"] == 0.1 and rec[0]["lower"] == [0.25] * 3 and rec[0]["half_width"] == 0.25
    assert merged.epsilon == 0.5 and merged.created == coarse.created  # the original's provenance kept
    merged.save(tmp_path / "m.h5")
    back = load_map(tmp_path / "m.h5")
    assert refinements(back) == rec
    np.testing.assert_array_equal(back.lower, merged.lower)
    np.testing.assert_array_equal(back.status, merged.status)
    again = merge_refinement(back, fine, slo, shi)
    assert len(refinements(again)) == 2
    assert json.loads(again.stats["refinements"])[0] == rec[0]


def test_merge_restores_status_2_where_prove_proves_a_piece():
    coarse = _map_with(np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.5], [0.0, 0.5, 0.0]]),
                       np.array([[0.5, 0.5, 0.5], [1.0, 1.0, 1.0], [0.5, 1.0, 0.5]]), np.array([2, 2, 1]))
    slo, shi = np.array([0.25, 0.25, 0.25]), np.array([0.75, 0.75, 0.75])
    fine = SMap(np.array([[0.4, 0.4, 0.4]]), np.array([[0.5, 0.5, 0.5]]), np.array([2]), joints=("a", "b", "c"),
                search_lower=slo, search_upper=shi, robot="synthetic", criterion="synthetic", epsilon=0.1)
    seen = []

    def prove(lo, hi):  # "proves" the pieces below the sub-box on the first coordinate
        seen.append((lo.copy(), hi.copy()))
        return hi[:, 0] <= 0.25

    merged = merge_refinement(coarse, fine, slo, shi, prove=prove)
    (lo, hi), = seen  # one call, on the pieces of the two proven boxes only (6 of them), none of the heuristic one
    assert len(lo) == 6 and np.all(np.all((lo >= 0) & (hi <= 1), axis=1))
    inside = np.all((merged.lower >= slo) & (merged.upper <= shi), axis=1)
    pieces = ~inside & (merged.status != 1)  # every coarse box is cut; the heuristic one's pieces stay 1
    low = merged.upper[:, 0] <= 0.25
    assert pieces.sum() == 6 and np.all(merged.status[pieces & low] == 2) and np.all(merged.status[pieces & ~low] == 0)
    (rec,) = refinements(merged)
    assert rec["pieces_of_proven"] == 6 and rec["pieces_reproven"] == int((hi[:, 0] <= 0.25).sum()) > 0
    with pytest.raises(SmapError, match="one flag per piece"):
        merge_refinement(coarse, fine, slo, shi, prove=lambda lo, hi: np.ones(1, bool))


def test_merge_encloses_what_the_coarse_map_enclosed_outside_the_sub_box():
    coarse = synthetic_map(3, epsilon=0.1, initial_splits=3, seed=2)
    slo, shi = np.array([0.3, 0.2, 0.1]), np.array([0.7, 0.6, 0.5])
    fine = synthetic_map(3, epsilon=0.03, initial_splits=3, seed=2, search_lower=slo, search_upper=shi)
    merged = merge_refinement(coarse, fine, slo, shi)
    rng = np.random.default_rng(0)
    k = rng.integers(len(coarse), size=3000)
    pts = rng.uniform(coarse.lower[k], coarse.upper[k])
    outside = ~np.all((slo < pts) & (pts < shi), axis=1)
    assert outside.sum() > 500
    assert merged.contains(pts[outside]).all()
    in_fine = fine.contains(pts[~outside])
    assert np.array_equal(merged.contains(pts[~outside]), in_fine | ~np.all((slo < pts[~outside]) & (pts[~outside] < shi), axis=1))
    vol = lambda m: np.prod(m.upper - m.lower, axis=1).sum()
    assert vol(merged) < vol(coarse)


def test_merge_refuses_mismatches():
    coarse = synthetic_map(3, epsilon=0.1, initial_splits=3)
    fine = synthetic_map(2, epsilon=0.05, initial_splits=2)
    with pytest.raises(SmapError, match="coordinates"):
        merge_refinement(coarse, fine, np.zeros(3), np.ones(3))
    fine3 = synthetic_map(3, epsilon=0.05, initial_splits=2)
    with pytest.raises(SmapError, match="leaves"):
        merge_refinement(coarse, fine3, np.full(3, -0.1), np.ones(3))
