"""Map queries against brute-force references written here, independently of smap_core.maps.query."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smap_core.cli import main
from smap_core.errors import SmapError
from smap_core.maps.smap import HeldCoordinateWarning, SMap, synthetic_map


# ----------------------------------------------------------------------------- references


def ref_box_distance(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Signed distance of one point q (k,) to each box: outside Euclidean, inside -margin."""
    out = np.empty(len(lo))
    for i in range(len(lo)):
        closest = np.minimum(np.maximum(q, lo[i]), hi[i])
        if np.all(closest == q):
            out[i] = -min(np.min(q - lo[i]), np.min(hi[i] - q))
        else:
            out[i] = np.linalg.norm(q - closest)
    return out


def ref_distance(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    d = ref_box_distance(q, lo, hi)
    return float(d[d <= 0].min()) if np.any(d <= 0) else float(d.min())  # most negative = deepest


def ref_sphere(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    c = (lo + hi) / 2
    r = np.linalg.norm((hi - lo) / 2, axis=1)
    return float(np.min(np.linalg.norm(c - q, axis=1) - r))  # eq. 18-19


def ref_segment_exact(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Liang-Barsky clipping of a + t (b - a), t in [0, 1], per box."""
    for i in range(len(lo)):
        t0, t1 = 0.0, 1.0
        ok = True
        for j in range(len(a)):
            dj = b[j] - a[j]
            if dj == 0:
                if not lo[i, j] <= a[j] <= hi[i, j]:
                    ok = False
                    break
                continue
            ta, tb = sorted(((lo[i, j] - a[j]) / dj, (hi[i, j] - a[j]) / dj))
            t0, t1 = max(t0, ta), min(t1, tb)
            if t0 > t1:
                ok = False
                break
        if ok:
            return True
    return False


def ref_segment_paper(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    c = (lo + hi) / 2
    r = np.linalg.norm((hi - lo) / 2, axis=1)
    qab = b - a
    half = np.linalg.norm(qab) / 2
    n = qab / np.linalg.norm(qab)
    found = False
    for j in range(len(lo)):
        if np.linalg.norm(c[j] - (a + b) / 2) - r[j] <= half:  # eq. 20
            ap = a - c[j]
            v = ap - (ap @ n) * n
            if v @ v - r[j] ** 2 <= 0:  # eq. 21-22
                found = True
    return found


def random_map(rng: np.random.Generator, k: int, m: int, dyadic: bool) -> SMap:
    if dyadic:  # boxes on a dyadic grid of [0, 1]^k: shared faces, exact ties
        level = rng.integers(2, 5, size=m)
        cells = rng.integers(0, 2 ** level[:, None], size=(m, k))
        lo = cells / 2.0 ** level[:, None]
        hi = lo + 1 / 2.0 ** level[:, None]
    else:
        lo = rng.uniform(0, 1, (m, k))
        hi = lo + rng.uniform(0.0, 0.2, (m, k))
        hi = np.minimum(hi, 1.0)
        flat = rng.random(m) < 0.1  # degenerate boxes, zero width along axis 0
        hi[flat, 0] = lo[flat, 0]
    return SMap(lo, hi, joints=[f"j{i}" for i in range(k)], search_lower=np.zeros(k), search_upper=np.ones(k))


def query_points(rng: np.random.Generator, smap: SMap, count: int) -> np.ndarray:
    k = smap.n
    q = rng.uniform(-0.2, 1.2, (count, k))
    i = rng.integers(0, len(smap), count // 3)
    q[: len(i)] = rng.uniform(smap.lower[i], smap.upper[i])  # inside boxes
    corner = rng.integers(0, 2, (len(i) // 2, k)).astype(bool)
    j = i[: len(corner)]
    q[len(i): len(i) + len(j)] = np.where(corner, smap.lower[j], smap.upper[j])  # on corners
    return q


# ----------------------------------------------------------------------------- distance


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(1, 7), m=st.integers(1, 120), dyadic=st.booleans())
def test_distance_matches_brute_force(seed: int, k: int, m: int, dyadic: bool) -> None:
    rng = np.random.default_rng(seed)
    smap = random_map(rng, k, m, dyadic)
    q = query_points(rng, smap, 40)
    d = smap.distance(q)
    ds = smap.distance(q, method="sphere")
    idx = smap.nearest(q)
    for p, dp, dsp, ip in zip(q, d, ds, idx):
        per_box = ref_box_distance(p, smap.lower, smap.upper)
        assert dp == pytest.approx(ref_distance(p, smap.lower, smap.upper), abs=1e-12)
        assert dsp == pytest.approx(ref_sphere(p, smap.lower, smap.upper), abs=1e-12)
        # the nearest box achieves the distance; ties go to the lowest index
        best = per_box[per_box <= 0].min() if np.any(per_box <= 0) else per_box.min()
        assert per_box[ip] == pytest.approx(best, abs=1e-12)
        assert ip == np.flatnonzero(np.abs(per_box - best) <= 0)[0] or abs(per_box[ip] - best) < 1e-12


def test_sphere_distance_bounds_exact_outside() -> None:
    rng = np.random.default_rng(3)
    smap = random_map(rng, 4, 200, True)
    q = rng.uniform(-0.3, 1.3, (500, 4))
    de, ds = smap.distance(q), smap.distance(q, method="sphere")
    out = de > 0
    assert np.all(ds[out] <= de[out] + 1e-12)  # spheres enclose boxes


def test_batch_shapes() -> None:
    smap = synthetic_map(3, epsilon=0.1)
    rng = np.random.default_rng(0)
    for shape in [(), (1,), (3, 1, 2)]:
        q = rng.uniform(0, 1, shape + (3,))
        d, h = smap.distance_and_gradient(q)
        assert d.shape == shape and h.shape == shape + (3,)
        assert smap.nearest(q).shape == shape
        assert smap.segment_intersects(q, q + 0.1).shape == shape
        flat = smap.distance(q.reshape(-1, 3))
        np.testing.assert_array_equal(d.reshape(-1), flat)


def test_gradient_matches_finite_differences() -> None:
    rng = np.random.default_rng(1)
    smap = random_map(rng, 3, 60, False)
    q = rng.uniform(-0.2, 1.2, (300, 3))
    for method in ("exact", "sphere"):
        d, h = smap.distance_and_gradient(q, method)
        assert np.allclose(np.linalg.norm(h, axis=-1), 1.0)
        eps = 1e-6
        fd = np.stack([(smap.distance(q + eps * e, method) - smap.distance(q - eps * e, method)) / (2 * eps)
                       for e in np.eye(3)], axis=-1)
        # where the distance is differentiable (no change of nearest box nearby) they agree
        stable = np.all([smap.nearest(q + s * eps * e, method) == smap.nearest(q, method)
                         for e in np.eye(3) for s in (-1, 1)], axis=0)
        ok = stable & (np.abs(d) > 1e-3)
        assert ok.sum() > 100
        np.testing.assert_allclose(h[ok], fd[ok], atol=1e-5)


def test_gradient_inside_is_outward_face_normal() -> None:
    smap = SMap([[0.0, 0.0]], [[1.0, 2.0]], joints=["a", "b"], search_lower=[0, 0], search_upper=[1, 2])
    d, h = smap.distance_and_gradient([[0.1, 1.0], [0.5, 1.95], [0.5, 1.0]])
    np.testing.assert_allclose(d, [-0.1, -0.05, -0.5])
    np.testing.assert_allclose(h, [[-1, 0], [0, 1], [-1, 0]])  # tie at the centre: axis 0, lower face


def test_held_and_unsearched_coordinates_are_projected_out() -> None:
    # coordinate 1 held at 0.3, coordinate 2 not searched (full range), 0 searched
    lo = np.array([[0.2, 0.3, -3.0], [0.6, 0.3, -3.0]])
    hi = np.array([[0.3, 0.3, 3.0], [0.7, 0.3, 3.0]])
    smap = SMap(lo, hi, joints=["a", "b", "c"], search_lower=[0, 0.3, -3], search_upper=[1, 0.3, 3],
                searched=[True, False, False])
    d, h = smap.distance_and_gradient([[0.0, 0.3, 2.0], [0.45, 0.3, -2.9], [0.65, 0.3, 0.0]])
    np.testing.assert_allclose(d, [0.2, 0.15, -0.05])
    assert np.all(h[:, 1:] == 0)
    with pytest.warns(HeldCoordinateWarning):
        smap.distance([0.0, 0.5, 0.0])
    assert bool(smap.segment_intersects([0.0, 0.3, -3.0], [0.25, 0.3, 3.0]))
    assert not bool(smap.segment_intersects([0.35, 0.3, -3.0], [0.55, 0.3, 3.0]))


def test_bad_queries() -> None:
    smap = synthetic_map(3, epsilon=0.1)
    with pytest.raises(SmapError, match="shape"):
        smap.distance([0.1, 0.2])
    with pytest.raises(SmapError, match="NaN"):
        smap.distance([0.1, np.nan, 0.2])
    with pytest.raises(SmapError, match="method"):
        smap.distance([0.1, 0.1, 0.2], method="fast")
    with pytest.raises(SmapError, match="method"):
        smap.segment_intersects([0.1, 0.1, 0.2], [0.2, 0.2, 0.2], method="line")
    with pytest.raises(SmapError, match="numbers"):
        smap.distance(["a", "b", "c"])
    with pytest.raises(SmapError, match="broadcast"):
        smap.segment_intersects(np.zeros((2, 3)), np.zeros((3, 3)))
    # one start, many ends: broadcasts
    assert smap.segment_intersects(np.zeros(3), np.full((4, 3), 0.5)).shape == (4,)


def test_empty_map() -> None:
    smap = SMap(np.zeros((0, 2)), np.zeros((0, 2)), joints=["a", "b"], search_lower=[0, 0], search_upper=[1, 1])
    assert np.isinf(smap.distance([0.5, 0.5]))
    assert not smap.segment_intersects([0, 0], [1, 1])


# ----------------------------------------------------------------------------- segments


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(1, 7), m=st.integers(1, 80), dyadic=st.booleans())
def test_segments_match_brute_force(seed: int, k: int, m: int, dyadic: bool) -> None:
    rng = np.random.default_rng(seed)
    smap = random_map(rng, k, m, dyadic)
    a = query_points(rng, smap, 30)
    b = a + rng.normal(0, 0.3, a.shape) * rng.choice([0.0, 1.0], size=(len(a), 1), p=[0.1, 0.9])
    b[::7, 0] = a[::7, 0]  # axis-parallel segments
    exact = smap.segment_intersects(a, b)
    paper = smap.segment_intersects(a, b, method="paper")
    for i in range(len(a)):
        assert exact[i] == ref_segment_exact(a[i], b[i], smap.lower, smap.upper)
        if np.linalg.norm(b[i] - a[i]) > 0:
            assert paper[i] == ref_segment_paper(a[i], b[i], smap.lower, smap.upper)
    # dense sampling can only find hits the exact test also reports
    t = np.linspace(0, 1, 201)[:, None, None]
    pts = a[None] + t * (b - a)[None]
    sampled = smap.contains(pts.reshape(-1, k)).reshape(len(t), len(a)).any(axis=0)
    assert np.all(exact[sampled])


def test_paper_segment_test_measures_the_infinite_line() -> None:
    smap = SMap([[0.0, 0.0]], [[0.2, 0.2]], joints=["a", "b"], search_lower=[-5, -5], search_upper=[5, 5])
    # the segment stops short of the box; its line passes through the box's sphere
    a, b = np.array([-0.5, 0.1]), np.array([-0.02, 0.1])
    assert not smap.segment_intersects(a, b)
    assert smap.segment_intersects(a, b, method="paper")


def test_synthetic_map_queries_agree_with_brute_force() -> None:
    from smap_core.maps.query import brute_distance, brute_segment

    smap = synthetic_map(4, epsilon=0.13)
    rng = np.random.default_rng(7)
    q = rng.uniform(0, 1, (400, 4))  # >= 256: the parallel kernels
    for method in ("exact", "sphere"):
        np.testing.assert_allclose(smap.distance(q, method), brute_distance(q, smap.lower, smap.upper, method),
                                   atol=1e-12)
    b = q + rng.normal(0, 0.1, q.shape)
    for method in ("exact", "paper"):
        np.testing.assert_array_equal(smap.segment_intersects(q, b, method),
                                      brute_segment(q, b, smap.lower, smap.upper, method))


# ----------------------------------------------------------------------------- CLI


def test_cli_query_and_segment(tmp_path, capsys) -> None:
    smap = synthetic_map(3, epsilon=0.1)
    path = tmp_path / "m.h5"
    smap.save(path)
    q = [0.9, 0.5, 0.5]
    assert main(["query", str(path), "--q", ",".join(map(str, q))]) == 0
    out = capsys.readouterr().out
    assert f"exact {float(smap.distance(q)):.6g}" in out and "inside       no" in out
    assert main(["segment", str(path), "--from", "0.9,0.5,0.5", "--to", "0.1,0.5,0.5"]) == 0
    assert "INTERSECTS" in capsys.readouterr().out
    assert main(["query", str(path), "--q", "0.1,0.2"]) == 2
    assert "smap: error:" in capsys.readouterr().err
    assert main(["segment", str(tmp_path / "missing.h5"), "--from", "0,0,0", "--to", "1,1,1"]) == 2


# ----------------------------------------------------------------------------- one kernel, two metrics


def _ref_values(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, method: str) -> np.ndarray:
    """Each box's value for the point q (k,): exact signed box distance, or eq. 18's sphere distance."""
    if method == "exact":
        return ref_box_distance(q, lo, hi)
    c = 0.5 * (lo + hi)
    return np.linalg.norm(q - c, axis=1) - 0.5 * np.linalg.norm(hi - lo, axis=1)


@pytest.mark.parametrize("method", ["exact", "sphere"])
def test_both_metrics_run_one_kernel_to_the_definitions(method) -> None:
    """Distance, nearest box (lowest index on ties) and gradient of both metrics, against the
    definitions, at random points, box centres, corners and face midpoints (serial and parallel)."""
    from smap_core.maps.query import BoxIndex

    m = synthetic_map(3, epsilon=0.1, seed=5)
    lo, hi = np.asarray(m.lower), np.asarray(m.upper)
    index = BoxIndex.build(lo, hi)
    rng = np.random.default_rng(7)
    pick = rng.choice(len(lo), 40, replace=False)
    face = 0.5 * (lo + hi)
    face[:, 0] = lo[:, 0]
    q = np.concatenate([rng.uniform(-0.2, 1.2, (300, 3)), 0.5 * (lo + hi)[pick], lo[pick], face[pick]])
    d, idx, h = index.distance(q, method)
    d_par, idx_par, h_par = index.distance(np.repeat(q, 2, axis=0), method)  # over the parallel threshold
    np.testing.assert_array_equal(d_par[::2], d)
    np.testing.assert_array_equal(idx_par[::2], idx)
    np.testing.assert_array_equal(h_par[::2], h)
    for b in range(len(q)):
        v = _ref_values(q[b], lo, hi, method)
        assert d[b] == pytest.approx(v.min(), abs=1e-12)
        ties = np.flatnonzero(v <= v.min() + 1e-12)
        assert idx[b] == ties[0] or (len(ties) > 1 and idx[b] in ties)
        i = idx[b]
        if method == "sphere":
            c = 0.5 * (lo[i] + hi[i])
            want = (q[b] - c) / np.linalg.norm(q[b] - c) if np.any(q[b] != c) else np.eye(3)[0]
        elif d[b] > 0:
            p = np.clip(q[b], lo[i], hi[i])
            want = (q[b] - p) / np.linalg.norm(q[b] - p)
        else:
            gaps = np.stack([q[b] - lo[i], hi[i] - q[b]], axis=1)  # (axis, lower/upper face)
            j, side = np.unravel_index(np.argmin(gaps), gaps.shape)
            want = np.zeros(3)
            want[j] = -1.0 if side == 0 else 1.0
        np.testing.assert_allclose(h[b], want, atol=1e-12)
    with pytest.raises(ValueError, match="exact.*sphere"):
        index.metric("manhattan")
