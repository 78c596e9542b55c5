"""refine_map and ``smap refine``: soundness against pinocchio, provenance, bad input."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from pin_reference import PinocchioRobot
from test_soundness import _singular_points

from smap_core.engine.refine import refine_map, refine_request
from smap_core.errors import SmapError
from smap_core.maps.merge import refinements
from smap_core.maps.smap import load_map

W, E = 0.03, 0.015


@pytest.fixture(scope="module")
def streamed():
    """The ``on_boxes`` batches of the ``refined`` fixture's run."""
    return []


@pytest.fixture(scope="module")
def refined(small_spatial_map, streamed):
    smap = small_spatial_map
    around = smap.centre[len(smap) // 2].copy()
    return smap, around, refine_map(smap, refine_request(smap, around, W, E, backend="process"), on_boxes=streamed.append)


def _rows(lower, upper, status):
    """The boxes as a set of rows (lower, upper, status), sorted: maps keep their own order."""
    rows = np.concatenate([lower, upper, np.asarray(status, dtype=np.float64)[:, None]], axis=1)
    return rows[np.lexsort(rows.T[::-1])]


def _inside_boxes(lo, hi, blo, bhi, tol=0.0):
    """(P,) bool: box p lies inside one of the boxes ``blo, bhi``."""
    return np.any(np.all((blo[None] <= lo[:, None] + tol) & (hi[:, None] <= bhi[None] + tol), axis=-1), axis=1)


def test_on_boxes_streams_the_fine_map_box_for_box(small_spatial_map):
    """The streamed batches, taken together, are the fine map's boxes (before the merge)."""
    from smap_core.engine.compute import compute_map

    smap = small_spatial_map
    # a small unit budget: many units per task, so leaves stream long before their task ends
    request = refine_request(smap, smap.centre[len(smap) // 3], W, E, backend="process", task_size=8, unit_budget=64)
    got = []
    fine = compute_map(request.map, backend=request.backend, on_boxes=got.append)
    finals = [b for b in got if b.final]
    units = [b for b in got if not b.final]
    assert len(units) > len({b.task for b in finals}), "no task streamed leaves before it ended: nothing to test"
    cat = lambda bs, k: np.concatenate([getattr(b, k) for b in bs])
    assert len(finals) == len({b.task for b in finals})  # one final batch per task
    np.testing.assert_array_equal(_rows(cat(finals, "lower"), cat(finals, "upper"), cat(finals, "status")),
                                  _rows(fine.lower, fine.upper, fine.status))
    order = {id(b): i for i, b in enumerate(got)}
    for f in finals:
        mine = [b for b in units if b.task == f.task]
        assert all(order[id(b)] < order[id(f)] for b in mine)  # a task's leaves come before its final boxes
        lo, hi = cat(mine, "lower"), cat(mine, "upper")
        # the leaves are the final boxes' region: each inside one of them, the volumes adding up
        assert _inside_boxes(lo, hi, f.lower, f.upper).all()
        vol = lambda a, b: float(np.prod((b - a)[:, smap.searched], axis=1).sum())
        assert vol(lo, hi) == pytest.approx(vol(f.lower, f.upper), rel=1e-12)
        assert set(np.unique(cat(mine, "status"))) <= {0, 1}  # the proofs come with the final boxes
    assert np.all(cat(got, "lower")[:, -1] == fine.search_lower[-1])  # the unsearched last joint spans its range


def test_refine_map_streams_the_boxes_it_merges(refined, streamed):
    _, _, merged = refined
    finals = [b for b in streamed if b.final]
    assert finals
    lo = np.concatenate([b.lower for b in finals])
    hi = np.concatenate([b.upper for b in finals])
    st = np.concatenate([b.status for b in finals])
    (rec,) = refinements(merged)
    assert len(lo) == rec["boxes"]
    # every streamed box is a box of the merged map, with its status
    mine = _rows(lo, hi, st)
    assert (_rows(merged.lower, merged.upper, merged.status)[:, None] == mine[None]).all(axis=-1).any(axis=0).all()


def test_clipped_pieces_of_proven_boxes_are_proven_again(refined):
    """A piece cut from a proven box keeps status 2 only where it holds a sign change of det J*."""
    smap, around, merged = refined
    lo, hi = _sub_box(smap, around)
    s = smap.searched
    (rec,) = refinements(merged)
    # the pieces: boxes of the merged map that are neither coarse boxes nor inside the sub-box
    coarse = _rows(smap.lower, smap.upper, smap.status)[:, :-1]
    rows = _rows(merged.lower, merged.upper, merged.status)
    is_coarse = (rows[:, None, :-1] == coarse[None]).all(axis=-1).any(axis=1)
    n = smap.n
    in_sub = np.all((rows[:, :n][:, s] >= lo[s] - 1e-12) & (rows[:, n:2 * n][:, s] <= hi[s] + 1e-12), axis=1)
    pieces = rows[~is_coarse & ~in_sub]
    assert len(pieces) == rec["pieces"] > 0 and rec["pieces_of_proven"] == rec["pieces"]  # the coarse map is all proven
    proven = pieces[pieces[:, -1] == 2]
    assert len(proven) == rec["pieces_reproven"] > 0
    # independently (pinocchio): both signs of det J* within each piece said proven
    ref = PinocchioRobot("spatial6")
    rng = np.random.default_rng(3)
    for row in proven[:: max(1, len(proven) // 25)]:
        plo, phi = row[:n].copy(), row[n:2 * n].copy()
        plo[~s] = phi[~s] = 0.0
        centre = 0.5 * (plo + phi)
        pts = [centre] + [np.where(np.arange(n) == i, v, centre) for i in np.flatnonzero(s) for v in (plo[i], phi[i])]
        pts += list(rng.uniform(plo, phi, (64, n)))
        dets = np.array([ref.det_generalized_jacobian(q) for q in pts])
        assert dets.max() > 0 > dets.min(), f"a piece said proven singular shows one sign of det J*: {row}"


def test_prove_pieces_refuses_a_box_without_a_sign_change(small_spatial_map):
    from smap_core.engine.refine import prove_pieces

    smap = small_spatial_map
    ref = PinocchioRobot("spatial6")
    s = smap.searched
    rng = np.random.default_rng(0)
    for _ in range(50):  # a tiny box where pinocchio's det J* keeps one sign at every sample
        c = rng.uniform(smap.search_lower, smap.search_upper)
        box_lo, box_hi = np.where(s, c - 1e-4, smap.search_lower), np.where(s, c + 1e-4, smap.search_upper)
        pts = rng.uniform(np.where(s, box_lo, 0.0), np.where(s, box_hi, 0.0), (32, smap.n))
        dets = np.array([ref.det_generalized_jacobian(q) for q in np.vstack([c * s, pts])])
        if dets.min() > 0 or dets.max() < 0:
            break
    else:
        pytest.fail("no box of one sign found")
    both = prove_pieces(smap, np.stack([box_lo, smap.lower[0]]), np.stack([box_hi, smap.upper[0]]))
    assert both.tolist() == [False, True]  # smap's first box is proven singular: its own proof succeeds


def _sub_box(smap, around):
    lo, hi = smap.search_lower.copy(), smap.search_upper.copy()
    s = smap.searched
    lo[s], hi[s] = np.maximum(around[s] - W, lo[s]), np.minimum(around[s] + W, hi[s])
    return lo, hi


def test_refined_map_encloses_pinocchio_singularities_of_the_sub_box(refined):
    smap, around, merged = refined
    lo, hi = _sub_box(smap, around)
    ref = PinocchioRobot("spatial6")
    rng = np.random.default_rng(1)
    points = []
    for _ in range(40):
        a, b = rng.uniform(lo, hi), rng.uniform(lo, hi)
        b[-1] = a[-1]  # the unsearched last joint: any value, held along the segment
        points += _singular_points(ref, a, b, samples=24)
    assert len(points) >= 5, "no singular configuration in the sub-box: the test proves nothing"
    q = np.array(points)
    inside = np.any(np.all((merged.lower[None] <= q[:, None]) & (q[:, None] <= merged.upper[None]), axis=-1), axis=1)
    assert inside.all(), f"{(~inside).sum()} of {len(q)} singular configurations lie outside the refined map"
    # and the refinement did refine: the sub-box holds smaller boxes than before
    in_sub = np.all((merged.lower >= lo - 1e-12) & (merged.upper <= hi + 1e-12), axis=1)
    widest = (merged.upper - merged.lower)[:, merged.searched].max(axis=1)
    assert in_sub.any() and widest[in_sub].max() <= E + 1e-12


def test_refined_map_keeps_both_provenances(refined, tmp_path):
    smap, around, merged = refined
    assert merged.epsilon == smap.epsilon and merged.created == smap.created
    assert merged.stats["seconds"] == smap.stats["seconds"]
    (rec,) = refinements(merged)
    lo, hi = _sub_box(smap, around)
    np.testing.assert_allclose(rec["lower"], lo)
    np.testing.assert_allclose(rec["upper"], hi)
    assert rec["epsilon"] == E and rec["seconds"] > 0 and rec["criterion"] == smap.criterion
    merged.save(tmp_path / "r.h5")
    back = load_map(tmp_path / "r.h5")
    assert refinements(back) == [rec]
    out = subprocess.run([sys.executable, "-m", "smap_core.cli", "info", str(tmp_path / "r.h5")],
                         capture_output=True, text=True, check=True).stdout
    assert "refined 1" in out and f"epsilon {E:g} rad" in out
    # unsearched joint stays unsearched, boxes keep its full range
    assert not back.searched[-1]
    assert np.all(back.lower[:, -1] == smap.search_lower[-1]) and np.all(back.upper[:, -1] == smap.search_upper[-1])


def test_refine_request_bad_input(small_spatial_map):
    smap = small_spatial_map
    q = smap.centre[0]
    with pytest.raises(SmapError, match="outside the map's search box"):
        refine_request(smap, q + 5.0, 0.1, 0.01)
    with pytest.raises(SmapError, match="half-width must be a positive"):
        refine_request(smap, q, 0.0, 0.01)
    with pytest.raises(SmapError, match="epsilon must be a positive"):
        refine_request(smap, q, 0.1, -1)
    with pytest.raises(SmapError, match="larger than the map's epsilon"):
        refine_request(smap, q, 0.1, 1.0)
    with pytest.raises(SmapError, match="needs 6 values"):
        refine_request(smap, q[:3], 0.1, 0.01)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "smap_core.cli", "refine", *args], capture_output=True, text=True, timeout=120)


def test_cli_refine_bad_input_is_one_line(small_spatial_map, tmp_path):
    path = tmp_path / "m.h5"
    small_spatial_map.save(path)
    q = ",".join(f"{v:.6f}" for v in small_spatial_map.centre[0])
    junk = tmp_path / "notes.txt"
    junk.write_text("precious")
    cases = [
        (["--around", "9,9,9,9,9,9", "--half-width", "0.1", "--epsilon", "0.01"], "outside"),
        (["--around", q, "--half-width", "0", "--epsilon", "0.01"], "half-width"),
        (["--around", q, "--half-width", "0.1", "--epsilon", "0"], "epsilon"),
        (["--around", q, "--half-width", "0.1", "--epsilon", "0.5"], "larger than"),
        (["--around", "1,2", "--half-width", "0.1", "--epsilon", "0.01"], "needs 6 values"),
        (["--around", q, "--half-width", "0.1", "--epsilon", "0.01", "--backend", "pool:x"], "bad backend"),
        (["--around", q, "--half-width", "0.1", "--epsilon", "0.01", "--backend", "pool:2", "--workers", "2"], "give one of"),
    ]
    for extra, what in cases:
        r = _cli(str(path), *extra, "--out", str(tmp_path / "o.h5"))
        assert r.returncode == 2, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and what in r.stderr, r.stderr
    r = _cli(str(path), "--around", q, "--half-width", "0.01", "--epsilon", "0.01", "--out", str(junk))
    assert r.returncode == 2 and "not a map" in r.stderr and junk.read_text() == "precious"
    assert not (tmp_path / "o.h5").exists()
    r = _cli(str(tmp_path / "missing.h5"), "--around", q, "--half-width", "0.1", "--epsilon", "0.01", "--out", str(tmp_path / "o.h5"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


def test_cli_refine_writes_a_map(small_spatial_map, tmp_path):
    path = tmp_path / "m.h5"
    small_spatial_map.save(path)
    q = ",".join(f"{v:.6f}" for v in small_spatial_map.centre[len(small_spatial_map) // 3])
    r = _cli(str(path), "--around", q, "--half-width", "0.012", "--epsilon", "0.01", "--backend", "process", "-q",
             "--out", str(path))
    assert r.returncode == 0, r.stderr
    back = load_map(path)
    assert len(refinements(back)) == 1 and len(back) != len(small_spatial_map)
