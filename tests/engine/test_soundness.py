"""Independent soundness check: every singular configuration found with pinocchio lies in the map.

On random segments inside the search region, sign changes of det J* computed with
pinocchio (not with smap_core's dynamics) are refined by bisection; each singular
configuration must lie inside some box of the map. Finding none fails the test.
"""

from __future__ import annotations

import numpy as np
import pytest
from pin_reference import PinocchioRobot

import smap_core
from smap_core.engine.compute import compute_map
from smap_core.engine.request import MapRequest


def _singular_points(ref: PinocchioRobot, a: np.ndarray, b: np.ndarray, samples: int = 48) -> list[np.ndarray]:
    ts = np.linspace(0.0, 1.0, samples)
    dets = np.array([ref.det_generalized_jacobian(a + t * (b - a)) for t in ts])
    found = []
    for i in np.flatnonzero(np.sign(dets[:-1]) * np.sign(dets[1:]) < 0):
        lo, hi, dlo = ts[i], ts[i + 1], dets[i]
        for _ in range(45):
            mid = 0.5 * (lo + hi)
            dm = ref.det_generalized_jacobian(a + mid * (b - a))
            if np.sign(dm) == np.sign(dlo):
                lo, dlo = mid, dm
            else:
                hi = mid
        found.append(a + 0.5 * (lo + hi) * (b - a))
    return found


def _check(smap, robot_name: str, segments: int, seed: int) -> int:
    ref = PinocchioRobot(robot_name)
    robot = smap_core.load_robot(robot_name)
    rng = np.random.default_rng(seed)
    lo, hi = smap.search_lower.copy(), smap.search_upper.copy()
    points = []
    for _ in range(segments):
        a, b = rng.uniform(lo, hi), rng.uniform(lo, hi)
        if not smap.searched[-1]:
            b[-1] = a[-1]  # the last joint is free over its range: any value, held on the segment
        points += _singular_points(ref, a, b)
    assert points, "no singular configuration found on the segments: the test proves nothing"
    q = np.array(points)
    # one point at a time against every box (plain comparisons, not the map's own index)
    inside = np.array([bool(np.any(np.all((smap.lower <= p) & (p <= smap.upper), axis=1))) for p in q])
    assert inside.all(), f"{(~inside).sum()} of {len(q)} singular configurations lie outside the map, e.g. {q[~inside][0]}"
    assert robot.n == q.shape[1]
    return len(q)


@pytest.fixture
def small_map(small_spatial_map):
    return small_spatial_map


def test_spatial_small_map_encloses_pinocchio_singularities(small_map):
    assert _check(small_map, "spatial6", segments=60, seed=0) >= 10


def test_planar_map_encloses_pinocchio_singularities(coarse_planar_map):
    assert _check(coarse_planar_map, "planar3", segments=80, seed=1) >= 10


def test_same_map_for_any_number_of_workers(small_map):
    other = compute_map(MapRequest.from_scenario("spatial6-small"), backend="pool:2")
    np.testing.assert_array_equal(small_map.lower, other.lower)
    np.testing.assert_array_equal(small_map.upper, other.upper)
    np.testing.assert_array_equal(small_map.status, other.status)


@pytest.mark.parametrize("which", ["spatial6", "planar3"])
def test_proven_singular_boxes_contain_a_sign_change(which, request):
    """Status 2 is a proof: check it independently with pinocchio on a sample of boxes."""
    smap = request.getfixturevalue("small_map" if which == "spatial6" else "coarse_planar_map")
    ref = PinocchioRobot(which)
    rng = np.random.default_rng(3)
    idx = np.flatnonzero(smap.status == 2)
    assert idx.size > 0
    for i in rng.choice(idx, size=min(15, idx.size), replace=False):
        lo, hi = smap.lower[i].copy(), smap.upper[i].copy()
        if not smap.searched[-1]:
            lo[-1] = hi[-1] = 0.0
        inner = lo + (hi - lo) * rng.uniform(size=(200, len(lo)))
        corners = lo + (hi - lo) * np.array([[(c >> b) & 1 for b in range(len(lo))] for c in range(2 ** len(lo))])
        samples = np.vstack([inner, corners, 0.5 * (lo + hi)])
        signs = {np.sign(ref.det_generalized_jacobian(c)) for c in samples}
        assert signs >= {1.0, -1.0}, f"box {i} has no sign change of det J* on {len(samples)} samples"


DATA = __import__("pathlib").Path(__file__).resolve().parents[2] / "data"


@pytest.mark.parametrize("name, segments", [("planar3", 60), ("spatial6", 40), ("spatial6-full", 25)])
def test_shipped_maps_enclose_pinocchio_singularities(name, segments):
    """The maps in data/ are the product: check them like a computed one (spatial6-full:
    a sample of segments across the whole robot's joint space)."""
    path = DATA / f"{name}.h5"
    assert path.is_file(), f"{path} is missing: data/README.md says how to make it"
    smap = smap_core.load_map(path)
    assert smap.robot_digest == smap_core.load_robot(smap.robot).digest
    assert _check(smap, smap.robot, segments=segments, seed=5) >= 5


@pytest.fixture(scope="module")
def full_limits_map():
    """spatial6-full (panda_joint1, 2, 4, 5, 6 over their joint limits) at a coarse epsilon,
    its tasks split into many work units: the frontier-split engine on the whole robot."""
    return compute_map(MapRequest.from_scenario("spatial6-full", epsilon=1.0, attempt_width=1.0, initial_splits=6, unit_budget=256), backend="pool:2")


@pytest.mark.slow  # about 75 s on 2 shared cores
def test_full_limits_map_encloses_pinocchio_singularities(full_limits_map):
    assert full_limits_map.stats["units"] > 4 * 16, "the tasks were not split into units"
    assert _check(full_limits_map, "spatial6", segments=40, seed=7) >= 10
