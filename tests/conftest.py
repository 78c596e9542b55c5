import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def small_spatial_map():
    """The spatial6-small scenario, computed once per test session (a few seconds)."""
    from smap_core.engine.compute import compute_map
    from smap_core.engine.request import MapRequest

    return compute_map(MapRequest.from_scenario("spatial6-small"), backend="process")


@pytest.fixture(scope="session")
def coarse_planar_map():
    """The planar3 region at a coarser precision (epsilon 0.04, 2^6 initial boxes)."""
    from smap_core.engine.compute import compute_map
    from smap_core.engine.request import MapRequest

    return compute_map(MapRequest.from_scenario("planar3", epsilon=0.04, initial_splits=6), backend="process")


def write_case_report(prefix: str, cases) -> None:
    """Add ``{prefix}.{operation}: count`` to the JSON file named by ``SMAP_CASE_REPORT``, if set."""
    import json
    import os

    path = os.environ.get("SMAP_CASE_REPORT")
    if path:
        old = json.load(open(path)) if os.path.exists(path) else {}
        old.update({f"{prefix}.{k}": v for k, v in cases.items()})
        with open(path, "w") as f:
            json.dump(old, f, indent=1, sort_keys=True)


def assert_same_map(a, b) -> None:
    """Two maps are the same: boxes and statuses bit for bit, the same search statistics."""
    import numpy as np

    np.testing.assert_array_equal(a.lower, b.lower)
    np.testing.assert_array_equal(a.upper, b.upper)
    np.testing.assert_array_equal(a.status, b.status)
    assert a.stats["boxes_evaluated"] == b.stats["boxes_evaluated"]
    assert a.stats["certified_fraction"] == pytest.approx(b.stats["certified_fraction"], rel=1e-12)


@pytest.fixture(scope="session")
def seven_map():
    """``(robot, smap)``: spatial7 and a small sampled map of rank J* < 6 (tests/seven_map.py)."""
    from seven_map import build_seven_map

    return build_seven_map()


@pytest.fixture(scope="session")
def seven_map_path(seven_map, tmp_path_factory):
    """The map of ``seven_map`` saved to a file."""
    path = tmp_path_factory.mktemp("seven") / "spatial7-small.h5"
    seven_map[1].save(path)
    return path


@pytest.fixture(scope="module")
def browser():
    """One headless Chromium per browser-test module (Debian's chromium, driven by playwright)."""
    from helpers.browser import chromium_path  # tests/app is on sys.path for the modules that use it

    path = chromium_path()
    if path is None:
        pytest.fail("the browser tests need Debian's chromium: apt-get install -y chromium (scripts/test.sh does it)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=path, headless=True)
        yield b
        b.close()
