"""The criterion ``pcs2``: ``pc2`` then ``pj2`` on a local subdivision of the boxes it fails.

Soundness is checked independently: the boxes it proves and ``pc2`` does not show no sign
change of ``det J*`` computed with pinocchio at dense samples. Its maps are never larger
than ``pc2``'s.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pin_reference import PinocchioRobot

import smap_core
from smap_core.engine import certificates as cert
from smap_core.engine.compute import compute_map


@pytest.fixture(scope="module")
def spatial():
    return smap_core.load_robot("spatial6")


@pytest.fixture(scope="module")
def wide_boxes(spatial):
    """Boxes 0.18 rad wide over the whole robot's joint space (the last joint held at 0)."""
    rng = np.random.default_rng(5)
    lo_s = np.array([-2.8973, -1.7628, -3.0718, -2.8973, -0.0175, 0.0])
    hi_s = np.array([2.8973, 1.7628, -0.0698, 2.8973, 3.7525, 0.0])
    width = np.array([0.18, 0.11, 0.18, 0.18, 0.12, 0.0])
    lo = rng.uniform(lo_s, hi_s - width, size=(48, 6))
    return lo, lo + width


def _assert_no_pinocchio_sign_change(lo, hi, boxes, *, seed):
    """Pinocchio's det J* keeps its sign at the corners and 40 random points of each box."""
    ref = PinocchioRobot("spatial6")
    rng = np.random.default_rng(seed)
    for b in boxes:
        corners = np.array(np.meshgrid(*[[lo[b, i], hi[b, i]] for i in range(6)], indexing="ij")).reshape(6, -1).T
        pts = np.concatenate([corners, lo[b] + rng.random((40, 6)) * (hi[b] - lo[b])])
        dets = np.array([ref.det_generalized_jacobian(q) for q in pts])
        assert np.all(dets > 0) or np.all(dets < 0), f"box {b} called free, but pinocchio's det J* changes sign in it"


def _quiet(fn, *args, **kw):
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        return fn(*args, **kw)


def test_pcs2_proves_what_pc2_proves_and_more(spatial, wide_boxes):
    lo, hi = wide_boxes
    base = _quiet(cert.CRITERIA["pc2"], spatial.model, lo, hi)
    strong = _quiet(cert.CRITERIA["pcs2"], spatial.model, lo, hi)
    assert np.all(strong[base]), "pcs2 must prove every box pc2 proves"
    assert np.count_nonzero(strong & ~base) >= 5, "the subdivision proves nothing more than pc2 on wide boxes"


def test_pcs2_verdicts_are_pc2s_or_the_subdivisions(spatial, wide_boxes):
    """``pcs`` runs pj, the subdivision and pa in the order that costs least: its verdicts
    are exactly "pc2 proves it, or every sub-box of the subdivision is proven"."""
    lo, hi = wide_boxes
    base = _quiet(cert.CRITERIA["pc2"], spatial.model, lo, hi)
    sub = _quiet(cert.subdivided, spatial.model, lo, hi, lambda m, a, b: cert.pj(m, a, b, order=2))
    np.testing.assert_array_equal(_quiet(cert.CRITERIA["pcs2"], spatial.model, lo, hi), base | sub)
    final = np.arange(len(lo)) % 2 == 0
    np.testing.assert_array_equal(_quiet(cert.CRITERIA["pcs2"], spatial.model, lo, hi, final=final), base | (sub & final))


def test_pcs2_free_boxes_show_no_pinocchio_sign_change(spatial, wide_boxes):
    lo, hi = wide_boxes
    base = _quiet(cert.CRITERIA["pc2"], spatial.model, lo, hi)
    strong = _quiet(cert.CRITERIA["pcs2"], spatial.model, lo, hi)
    gained = np.flatnonzero(strong & ~base)[:8]
    assert gained.size, "no box proven by the subdivision alone: the check proves nothing"
    _assert_no_pinocchio_sign_change(lo, hi, gained, seed=11)


def test_final_mask_limits_the_subdivision(spatial, wide_boxes):
    lo, hi = wide_boxes
    base = _quiet(cert.CRITERIA["pc2"], spatial.model, lo, hi)
    none = _quiet(cert.CRITERIA["pcs2"], spatial.model, lo, hi, final=np.zeros(len(lo), bool))
    np.testing.assert_array_equal(none, base)
    half = np.arange(len(lo)) % 2 == 0
    some = _quiet(cert.CRITERIA["pcs2"], spatial.model, lo, hi, final=half)
    full = _quiet(cert.CRITERIA["pcs2"], spatial.model, lo, hi)
    np.testing.assert_array_equal(some[half], full[half])
    np.testing.assert_array_equal(some[~half], base[~half])


@pytest.mark.parametrize("axis", ["widest", "sensitive"])
def test_subdivided_gives_up_where_det_changes_sign(spatial, axis):
    """A box around a singular configuration is never proven, whatever the test says;
    a box far from it is proven exactly when every sub-box passes the test."""
    # A zero of det J* on a segment (bisection on the float det J*).
    det = spatial.det_generalized_jacobian
    a, b = np.array([0.3, -1.0, -0.30, 0.05, 0.7, 0.0]), np.array([0.3, -1.0, -0.45, 0.05, 0.7, 0.0])
    assert det(a) * det(b) < 0
    for _ in range(50):
        m = 0.5 * (a + b)
        a, b = (m, b) if det(m) * det(b) < 0 else (a, m)
    q = 0.5 * (a + b)
    w = np.array([0.05, 0.05, 0.05, 0.05, 0.05, 0.0])
    lo, hi = np.stack([q - w, q + 4 * w]), np.stack([q + w, q + 5 * w])
    always = lambda m, x, y: np.ones(len(x), dtype=bool)  # noqa: E731
    never = lambda m, x, y: np.zeros(len(x), dtype=bool)  # noqa: E731
    out = _quiet(cert.subdivided, spatial.model, lo, hi, always, depth=4, axis=axis)
    assert not out[0], "a box with a zero of det J* inside was called free"
    assert out[1], "a box whose sub-boxes all pass the test was not proven"
    assert not _quiet(cert.subdivided, spatial.model, lo, hi, never, depth=4, axis=axis).any()


@pytest.mark.parametrize("v", [2, 5])
def test_sensitivity_is_the_variation_along_each_side(v):
    """For a linear ``det`` ``sum a_i x_i``, the variation along side ``i`` is ``|a_i| w_i``
    from the face centres (``v > 3``) and from the corners (``v <= 3``) alike; the score is
    that times ``w_i``, and the cut goes across the side of the largest score."""
    from smap_core.engine import probes

    rng = np.random.default_rng(v)
    n = v + 1
    lo = rng.uniform(-1, 0, (6, n))
    hi = lo + np.r_[rng.uniform(0.1, 0.5, v), 0.0]
    hi[:, -1] = lo[:, -1]
    a = rng.normal(size=n)
    pts = probes.sample_points(lo, hi)
    det = pts @ a
    axes = np.arange(v)
    score = cert._sensitivity(lo, hi, axes, det)
    np.testing.assert_allclose(score, np.abs(a[:v]) * (hi - lo)[:, :v] ** 2, rtol=1e-12, atol=1e-15)
    lo2, hi2 = cert._bisect_widest(lo, hi, axes, score)
    cut = np.argmax(score, axis=1)
    rows = np.arange(len(lo))
    np.testing.assert_array_equal(hi2[2 * rows, cut], 0.5 * (lo[rows, cut] + hi[rows, cut]))
    np.testing.assert_array_equal(lo2[2 * rows + 1, cut], hi2[2 * rows, cut])


def _face_reach(robot, lo, hi):
    """|det(c)| over half the sum of |det(c + r_i e_i) - det(c - r_i e_i)|, in floats."""
    c, r = 0.5 * (lo + hi), 0.5 * (hi - lo)
    det = robot.det_generalized_jacobian
    lin = np.zeros(len(lo))
    for i in np.flatnonzero(np.any(hi > lo, axis=0)):
        e = np.zeros(lo.shape[1])
        e[i] = 1.0
        lin += 0.5 * np.abs(det(c + r[:, i : i + 1] * e) - det(c - r[:, i : i + 1] * e))
    return np.abs(det(c)) / lin


def test_reach_is_the_linear_models_distance_to_zero():
    c, a = 2.0, np.array([0.5, -0.5, 0.25, 0.25, 0.5])  # a linear det: its zero lies at the corner, reach 1
    det = np.concatenate([[c], np.ravel(np.stack([c - a, c + a], axis=1))])[None]
    np.testing.assert_allclose(cert.reach(det, 5), [1.0])
    np.testing.assert_allclose(cert.reach(-3 * det, 5), [1.0])
    np.testing.assert_allclose(cert.reach(det + 2.0, 5), [2.0])
    assert np.isinf(cert.reach(det[:, :7], 3)).all()  # corner samples: no reach


def test_pcs3r_is_the_strong_test_alone_above_epsilon_where_it_reaches(spatial, wide_boxes):
    """``pcs3r`` on the boxes the search bisects (``final`` False) gives ``pj3``'s verdicts
    in the frame of body 2 where their reach is at least ``1 + REACH_SLOPE (rho -
    REACH_RADIUS)`` (``rho`` the half-diagonal) and proves nothing where it is not; at
    epsilon, exactly the verdicts of ``pcs3``'s cascade in that frame (cut by sensitivity,
    ``pj2`` first), whatever their order; the search's samples give the same verdicts as
    its own."""
    lo, hi = wide_boxes
    lo2, hi2 = lo.copy(), lo + 2 * (hi - lo)  # wider boxes, as the search tries above epsilon
    root = cert.rooted(spatial.model)
    final = np.arange(len(lo)) % 2 == 0
    L, H = np.where(final[:, None], lo, lo2), np.where(final[:, None], hi, hi2)
    got = _quiet(cert.CRITERIA["pcs3r"], spatial.model, L, H, final=final)
    rho = 0.5 * np.linalg.norm(H - L, axis=1)
    tried = _face_reach(spatial, L, H) >= 1 + cert.REACH_SLOPE * (rho - cert.REACH_RADIUS)
    wide = ~final
    assert tried[wide].any() and not tried[wide].all(), "the wide boxes should be tried in part"
    strong = _quiet(cert.pj, spatial.model, L[wide], H[wide], order=3, root=root)
    np.testing.assert_array_equal(got[wide], strong & tried[wide])
    assert strong[~tried[wide]].mean() < 0.5, "the boxes not tried are mostly ones pj3 fails"
    cascade = _quiet(cert.pcs3, spatial.model, L[final], H[final], root=root, axis="sensitive")
    np.testing.assert_array_equal(got[final], cascade)
    assert got[final].any() and not got[final].all()

    samples = cert.float_kernels.det_generalized_jacobian(spatial.model, cert.sample_points(L, H).reshape(-1, 6)).reshape(len(L), -1)
    np.testing.assert_array_equal(_quiet(cert.CRITERIA["pcs3r"], spatial.model, L, H, final=final, samples=samples), got)
    cheap = _quiet(cert.pj, spatial.model, L[final], H[final], order=2, root=root)
    strong = _quiet(cert.pj, spatial.model, L[final], H[final], order=3, root=root)
    assert not np.any(cheap & ~strong) and cheap.any() and not strong.all()


def test_pcs3r_at_epsilon_gives_the_cascades_verdicts_where_the_subdivision_comes_first(spatial):
    """Epsilon-wide boxes of low reach (their own test after the subdivision): ``pcs3r``
    proves exactly those that its own test or the subdivision proves, in either order."""
    rng = np.random.default_rng(8)
    lo_s = np.array([-2.8973, -1.7628, -3.0718, -2.8973, -0.0175, 0.0])
    hi_s = np.array([2.8973, 1.7628, -0.0698, 2.8973, 3.7525, 0.0])
    width = np.array([0.18, 0.11, 0.18, 0.18, 0.12, 0.0])
    lo = rng.uniform(lo_s, hi_s - width, size=(3000, 6))
    hi = lo + width
    r = _face_reach(spatial, lo, hi)
    low = np.flatnonzero((r >= 0.9) & (r < cert.REACH_FINEST))[:40]
    lo, hi = lo[low], hi[low]
    root = cert.rooted(spatial.model)
    given, pa = [], cert.pa

    def recorded_pa(model, a, b, **kw):
        given.append(a.copy())
        return pa(model, a, b, **kw)

    cert.pa = recorded_pa
    try:
        got = _quiet(cert.CRITERIA["pcs3r"], spatial.model, lo, hi, final=np.ones(len(lo), bool))
    finally:
        cert.pa = pa
    own = _quiet(cert.pj, spatial.model, lo, hi, order=3, root=root)
    cascade = _quiet(cert.pcs3, spatial.model, lo, hi, root=root, axis="sensitive")
    np.testing.assert_array_equal(got, cascade)
    assert own.any() and got.any() and not got.all(), "no box of low reach proven by its own test: the order is not checked"
    # pa gets only the boxes left open without a float sign change among their corners
    corners = cert.corner_points(lo, hi, [0, 1, 2, 3, 4])
    det = spatial.det_generalized_jacobian(corners.reshape(-1, 6)).reshape(len(lo), -1)
    change = (det.max(axis=1) > 0) & (det.min(axis=1) < 0)
    assert change[~got].any(), "no open box with a corner sign change: the filter is not checked"
    sent = np.concatenate(given) if given else np.zeros((0, 6))
    expected = lo[~got & ~change]
    assert len(sent) == len(expected) and np.all(np.isin(sent[:, 0], expected[:, 0]))


def test_pcs3r_subdivision_free_boxes_show_no_pinocchio_sign_change(spatial, wide_boxes):
    """Boxes ``pcs3r`` proves only through its subdivision (cut by sensitivity, given up at
    a corner sign change): no pinocchio sign change at their corners and inside."""
    lo, hi = wide_boxes
    root = cert.rooted(spatial.model)
    base = _quiet(cert.pj, spatial.model, lo, hi, order=3, root=root)
    strong = _quiet(cert.CRITERIA["pcs3r"], spatial.model, lo, hi, final=np.ones(len(lo), bool))
    assert np.all(strong[base])
    gained = np.flatnonzero(strong & ~base)[:8]
    assert gained.size, "no box proven by the subdivision alone: the check proves nothing"
    _assert_no_pinocchio_sign_change(lo, hi, gained, seed=12)


def test_pcs2_map_never_larger_than_pc2(small_spatial_map):
    strong = compute_map("spatial6-small", criterion="pcs2", workers=1)
    s = strong.searched
    vol = lambda m: float(np.sum(np.prod((m.upper - m.lower)[:, s], axis=1)))  # noqa: E731
    assert vol(strong) < vol(small_spatial_map), "pcs2 freed nothing on spatial6-small"
    rng = np.random.default_rng(2)
    pts = strong.lower[:, None] + rng.random((len(strong.lower), 4, 6)) * (strong.upper - strong.lower)[:, None]
    assert small_spatial_map.contains(pts.reshape(-1, 6)).all(), "a point of the pcs2 map lies outside the pc2 map"
    # Independently: the singular configurations pinocchio finds on random segments lie in it.
    from test_soundness import _check

    assert _check(strong, "spatial6", segments=60, seed=4) >= 10


def test_grid_proof_of_singular_boxes(spatial):
    """``proven_singular_grid`` proves what ``proven_singular`` proves and more; each box it
    proves has a pinocchio sign change between two of its grid points."""
    from smap_core.engine import probes

    from smap_core.resources import shipped

    det = spatial.det_generalized_jacobian
    # Boxes of the shipped whole-robot map, a sample of each status (its pcs3 statuses come
    # from the grid: among the proven singular ones are boxes the sample points miss).
    smap = smap_core.load_map(shipped("data") / "spatial6-full.h5")
    pick = np.concatenate([idx[np.linspace(0, len(idx) - 1, min(40, len(idx))).astype(int)]
                           for idx in (np.flatnonzero(smap.status == k) for k in (0, 2)) if len(idx)])
    lo, hi = smap.lower[pick].copy(), smap.upper[pick].copy()
    lo[:, ~smap.searched] = hi[:, ~smap.searched] = 0.0  # the unsearched joint, held as in the search
    base = _quiet(probes.proven_singular, spatial.model, lo, hi, det)
    grid = _quiet(probes.proven_singular_grid, spatial.model, lo, hi, det)
    assert np.all(grid[base])
    from smap_core.engine.certificates import GRID_PROOF

    if smap.criterion in GRID_PROOF:  # the map's statuses are the grid's
        np.testing.assert_array_equal(grid, smap.status[pick] == 2)
    else:  # the sample points' (proven_singular)
        np.testing.assert_array_equal(base, smap.status[pick] == 2)
    gained = np.flatnonzero(grid & ~base)
    assert gained.size, "the grid proved no box the sample points do not: the test proves nothing"
    ref = PinocchioRobot("spatial6")
    for b in gained[:5]:
        pts = probes.grid_points(lo[b : b + 1], hi[b : b + 1])[0]
        dets = np.array([ref.det_generalized_jacobian(q) for q in pts])
        assert dets.max() > 0 > dets.min(), f"box {b} proven singular, but pinocchio's det J* keeps its sign on the grid"


def test_pcs3r_map_never_larger_than_pcs3s_and_holds_pinocchio_singularities():
    """``pcs3r`` (``pcs3`` with J* in the frame of body 2): its map on spatial6-small has at
    most ``pcs3``'s volume, and the singular configurations pinocchio finds on random
    segments lie in it."""
    base = compute_map("spatial6-small", criterion="pcs3", workers=1)
    rooted = compute_map("spatial6-small", criterion="pcs3r", workers=1)
    assert rooted.criterion == "pcs3r"
    s = rooted.searched
    vol = lambda m: float(np.sum(np.prod((m.upper - m.lower)[:, s], axis=1)))  # noqa: E731
    assert vol(rooted) <= vol(base)
    from test_soundness import _check

    assert _check(rooted, "spatial6", segments=60, seed=4) >= 10
