"""The explorer's on-demand certificates, box picking and no-map start without a browser
(app/logic/certified.py, app/logic/picking.py, app/logic/maps.py, app/scene/map_view.py's
point precision, app/review/single_file.py's folding)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import smap_core
from app.__main__ import build_parser
from app.logic.certified import LIVE_BUDGET, VERDICT_RGB, PathVerdict, certify_at, certify_polyline
from app.logic.maps import DATA_DIR, MapEntry, default_map_path, prepare
from app.logic.picking import describe_box, in_rect, produced_by, project, ray_pick, region_of
from app.scene.map_view import point_precision
from smap_core.errors import SmapError
from smap_core.maps.smap import SMap


@pytest.fixture(scope="module")
def spatial6():
    return smap_core.load_robot("spatial6")


def test_default_map_is_the_whole_robot() -> None:
    assert default_map_path().name == "spatial6-full.h5"
    assert (DATA_DIR / "spatial6.h5").is_file()  # the small maps stay for the Map tab's list


def test_no_map_entry_spans_the_joint_limits(spatial6) -> None:
    entry, robot = prepare(None, "spatial6")
    smap = entry.smap
    assert entry.placeholder and entry.cache is None and len(smap) == 0
    assert np.array_equal(smap.search_lower, robot.lower) and np.array_equal(smap.search_upper, robot.upper)
    assert smap.searched.tolist() == [True, True, True, True, True, False]  # all free joints but the last
    with pytest.raises(SmapError, match="--robot"):
        prepare(None, None)


def test_robot_alone_on_the_command_line_means_no_map() -> None:
    args = build_parser().parse_args(["--robot", "spatial6"])
    assert args.map is None and args.robot == "spatial6"


def test_certified_readout_holds_against_sign_changes(spatial6) -> None:
    """r_lo: no det J* sign change within it along random rays (the float det as the independent check)."""
    q = 0.5 * (spatial6.lower + spatial6.upper)
    c = certify_at(spatial6, q, budget=LIVE_BUDGET)
    assert c.inside and c.r_lo > 0.02 and c.budget == LIVE_BUDGET and c.seconds > 0
    rng = np.random.default_rng(0)
    d0 = np.sign(spatial6.det_generalized_jacobian(q))
    for _ in range(24):
        u = rng.normal(size=6)
        u[5] = 0.0
        u /= np.linalg.norm(u)
        for t in np.linspace(0.0, c.r_lo, 12)[1:]:
            p = np.clip(q + t * u, spatial6.lower, spatial6.upper)
            assert np.sign(spatial6.det_generalized_jacobian(p)) == d0
    assert "[r_lo, r_hi]" in c.markdown_rows() and f"{c.r_lo:.4f}" in c.markdown_rows()


def test_certified_readout_outside_the_limits_certifies_nothing(spatial6) -> None:
    q = 0.5 * (spatial6.lower + spatial6.upper)
    q[0] = spatial6.upper[0] + 0.5
    c = certify_at(spatial6, q)
    assert not c.inside and c.r_lo == 0.0
    assert "nothing is certified" in c.markdown_rows()


def test_path_verdict_colours_and_crossing_point(spatial6) -> None:
    path = np.array([[0.0, 0.0, -1.0, 0.0, 1.0, 0.0], [0.0, 0.0, -2.0, 0.0, 1.0, 0.0], [0.0, 0.0, -3.0, 0.0, 1.0, 0.0]])
    v = PathVerdict(path, "crosses", 0.02, 1, 0.25, 0.1, 10, "")
    assert np.allclose(v.point, [0.0, 0.0, -2.25, 0.0, 1.0, 0.0])
    cols = v.segment_colors()
    assert tuple(cols[1]) == VERDICT_RGB["crosses"] and tuple(cols[0]) != VERDICT_RGB["crosses"]
    free = PathVerdict(path, "free", 0.02, None, None, 0.1, 10, "")
    assert free.point is None and all(tuple(c) == VERDICT_RGB["free"] for c in free.segment_colors())
    with pytest.raises(SmapError, match="two waypoints"):
        certify_polyline(spatial6, path[:1], 0.02)


def test_certified_path_through_a_singular_configuration_crosses(spatial6) -> None:
    """panda_joint4 from -1.0 to -0.07 passes the elbow singularity near its upper limit (det J* changes sign)."""
    a = 0.5 * (spatial6.lower + spatial6.upper)
    b = a.copy()
    a[2], b[2] = -2.9, -0.1
    dets = [spatial6.det_generalized_jacobian(a + t * (b - a)) for t in np.linspace(0, 1, 200)]
    assert np.any(np.diff(np.sign(dets)) != 0)  # the reference: a float sign change on the segment
    v = certify_polyline(spatial6, np.stack([a, b]), 0.01, budget=4000)
    assert v.verdict == "crosses" and v.segment == 0 and v.point is not None
    det_at = [spatial6.det_generalized_jacobian(v.point + s * (b - a) * 0.02) for s in (-1, 1)]
    assert np.sign(det_at[0]) != np.sign(det_at[1])  # the crossing is where the sign changes


def test_ray_pick_takes_the_nearest_box_on_the_ray() -> None:
    centres = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 2.0], [5.0, 5.0, 5.0]])
    sizes = np.ones((3, 3))
    assert ray_pick(np.array([0.0, 0.0, 10.0]), np.array([0.0, 0.0, -1.0]), centres, sizes) == 1
    assert ray_pick(np.array([0.0, 0.0, -10.0]), np.array([0.0, 0.0, 1.0]), centres, sizes) == 0
    assert ray_pick(np.array([3.0, 0.0, 10.0]), np.array([0.0, 0.0, -1.0]), centres, sizes) is None


def test_projection_puts_the_look_at_point_in_the_centre() -> None:
    """A camera at the origin looking along +x (OpenCV axes: z forward, y down) sees (5, 0, 0) in the middle."""
    from scipy.spatial.transform import Rotation

    R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # columns: camera x, y, z in the world
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    pts = np.array([[5.0, 0.0, 0.0], [5.0, 0.0, 1.0], [5.0, -1.0, 0.0], [-5.0, 0.0, 0.0]])
    s = project(pts, np.zeros(3), np.array([w, x, y, z]), np.radians(60.0), 1.5)
    assert np.allclose(s[0], [0.5, 0.5])
    assert s[1, 1] < 0.5  # world up is screen up
    assert s[2, 0] > 0.5  # world -y is to the right when looking along +x
    assert np.all(np.isnan(s[3]))  # behind the camera
    assert in_rect(s[:3], (0.4, 0.4), (0.6, 0.6)).tolist() == [True, False, False]


def test_region_of_covers_the_boxes() -> None:
    lo = np.array([[0.0, 0.0, 5.0], [1.0, -1.0, 5.0]])
    hi = np.array([[0.5, 0.5, 6.0], [2.0, 0.0, 6.0]])
    around, w = region_of(lo, hi, np.array([True, True, False]))
    assert np.allclose(around[:2], [1.0, -0.25]) and w == pytest.approx(1.0)


def test_describe_box_names_joints_status_and_refinement() -> None:
    smap = SMap(np.array([[0.0, 0.0, 0.0], [0.6, 0.6, 0.0]]), np.array([[0.5, 0.5, 1.0], [0.7, 0.7, 1.0]]),
                np.array([2, 0], dtype=np.uint8), joints=["a", "b", "c"], search_lower=np.zeros(3),
                search_upper=np.ones(3), searched=np.array([True, True, False]), criterion="pc2", epsilon=0.1,
                stats={"refinements": json.dumps([{"lower": [0.55, 0.55, 0.0], "upper": [0.8, 0.8, 1.0],
                                                   "epsilon": 0.02, "around": [0.67, 0.67, 0.0]}])})
    rows = {tuple(np.round(smap.lower[i], 3)): i for i in range(len(smap))}
    first, second = rows[(0.0, 0.0, 0.0)], rows[(0.6, 0.6, 0.0)]
    text = describe_box(smap, first, ["a", "b", "c"])
    assert "proven singular" in text and "| a | `+0.0000` | `+0.5000` |" in text and "the map's run" in text
    assert "every value of c" in text
    assert "refinement 1" in produced_by(smap, smap.lower[second], smap.upper[second])
    assert "undecided" in describe_box(smap, second, ["a", "b", "c"])


def test_points_in_float16_only_where_its_rounding_is_small() -> None:
    pts = np.random.default_rng(0).random((100, 3)).astype(np.float32) * 1.2
    assert point_precision(pts, 0.05) == "float16"  # float16 spacing near 1.2 m is about 0.001 m
    assert point_precision(pts, 0.005) == "float32"


def test_one_file_review_folds_the_folder(tmp_path) -> None:
    from app.review.single_file import fold

    folder = tmp_path / "r"
    folder.mkdir()
    png = b"\x89PNG\r\n\x1a\n" + b"0" * 20
    (folder / "fig2.png").write_bytes(png)
    (folder / "scene.html").write_text('<html><head></head><body><script>window.x="a&b";</script></body></html>')
    (folder / "index.html").write_text(
        '<html><body><a href="provenance.html">How the map was made</a>'
        '<iframe id="viewer" src="viewer.html?playbackPath=scene.viser" title="3-D playback"></iframe>'
        '<p><a href="viewer.html?playbackPath=scene.viser">Open the 3-D view alone</a></p>'
        "<img src='fig2.png' alt='f'></body></html>")
    (folder / "provenance.html").write_text('<html><body><h1>Provenance</h1><p><a href="index.html">Back to the review</a></p>'
                                            "<pre>digest 1234</pre></body></html>")
    page = fold(folder)
    assert "srcdoc=" in page and "&quot;a&amp;b&quot;" in page  # the viewer page, escaped into the attribute
    assert "viewer.html" not in page and "provenance.html" not in page and 'href="#provenance"' in page
    assert "data:image/png;base64," in page and "digest 1234" in page


def test_carried_certificate_is_implied_by_the_last_proof(spatial6) -> None:
    """r_lo - d and r_hi + d at a configuration d away (triangle inequality); beyond half r_lo: a new proof."""
    from app.logic.certified import CARRY_FRACTION, carry, searched_joints

    searched = searched_joints(spatial6)
    assert searched.tolist() == [True, True, True, True, True, False]
    q = 0.5 * (spatial6.lower + spatial6.upper)
    c = certify_at(spatial6, q, budget=LIVE_BUDGET)
    step = np.zeros(6)
    step[0], step[5] = 0.3 * c.r_lo, 1.0  # the last joint does not count
    near = carry(c, q + step, searched)
    assert near is not None and near.carried == pytest.approx(0.3 * c.r_lo)
    assert near.r_lo < c.r_lo - 0.3 * c.r_lo and near.r_lo == pytest.approx(0.7 * c.r_lo)
    if c.r_hi is not None:
        assert near.r_hi > c.r_hi + 0.3 * c.r_lo - 1e-15
    # every configuration of the carried ball lies in the proven one
    rng = np.random.default_rng(1)
    u = rng.normal(size=(200, 6))
    u[:, 5] = 0.0
    u *= (near.r_lo * rng.random((200, 1))) / np.linalg.norm(u, axis=1, keepdims=True)
    assert np.all(np.linalg.norm(((q + step + u) - q)[:, searched], axis=1) <= c.r_lo)
    far = np.zeros(6)
    far[1] = CARRY_FRACTION * c.r_lo * 1.01
    assert carry(c, q + far, searched) is None
    assert "carried from the proof" in near.markdown_rows()


def test_map_clearance_beside_the_live_proof(spatial6) -> None:
    """The whole-robot map's certified clearance is taken when larger; a map that holds a joint the
    proofs vary (a slice only) gives nothing."""
    from app.logic.certified import map_clearance, searched_joints

    q = 0.5 * (spatial6.lower + spatial6.upper)
    full = MapEntry.open(DATA_DIR / "spatial6-full.h5", spatial6, background=False).smap
    r_map = map_clearance(full, q, spatial6)
    assert r_map == pytest.approx(float(full.certified_clearance(q).value)) and r_map > 0
    c = certify_at(spatial6, q, cache=full, budget=16)
    assert c.r_lo >= r_map and (c.source == "map") == (r_map > certify_at(spatial6, q, budget=16).r_lo)
    held = SMap(np.zeros((0, 6)), np.zeros((0, 6)), np.zeros(0, np.uint8), joints=list(spatial6.joint_names),
                search_lower=np.where(np.arange(6) == 2, q, spatial6.lower),
                search_upper=np.where(np.arange(6) == 2, q, spatial6.upper), searched=np.array([1, 1, 0, 1, 1, 0], bool))
    assert np.any(held.held & searched_joints(spatial6)) and map_clearance(held, q, spatial6) == 0.0
