"""The explorer's readout shows the certified clearance beside the paper's distances."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.logic.readout import readout
from smap_core.maps.smap import load_map
from smap_core.robot.robot import load_robot

DATA = Path(__file__).resolve().parents[2] / "data"


@pytest.fixture(scope="module")
def spatial6():
    return load_map(DATA / "spatial6.h5"), load_robot("spatial6")


def test_readout_near_a_face(spatial6) -> None:
    smap, robot = spatial6
    r = readout(smap, robot, np.array([0.01, -0.53, -0.32, 0.15, 1.56, 0.0]))
    assert r.distance_exact == pytest.approx(0.0727, abs=1e-4)  # the paper's distance, kept
    assert r.clearance <= 0.0064 and not r.outside
    md = r.markdown()
    assert "| certified clearance | `0.0058` rad (bounded by the search box's panda_joint4 upper face" in md
    assert "| distance (exact) | `+0.0727` rad |" in md
    assert "indexing..." in r.markdown(indexing=True)


def test_readout_outside_the_search_box(spatial6) -> None:
    smap, robot = spatial6
    r = readout(smap, robot, np.array([-0.2, -0.9, -0.35, 0.05, 1.0, 0.0]))
    assert r.outside and r.clearance == 0.0
    assert "outside the search box: nothing is certified" in r.markdown()
    assert r.distance_exact > 0  # the paper's distance says nothing of this


def test_explorer_finds_the_robot_of_a_map_whose_spec_was_deleted(tmp_path) -> None:
    import shutil

    from app.logic.maps import prepare
    from smap_core.engine.compute import compute_map

    spec = tmp_path / "spec" / "p3.toml"
    spec.parent.mkdir()
    shutil.copy(Path(__file__).resolve().parents[2] / "assets" / "robots" / "planar3.toml", spec)
    smap = compute_map(robot=str(spec), lower=[-1.5, -1.5, -0.7], upper=[1.5, 1.5, 0.7], epsilon=0.4,
                       initial_splits=3, workers=1)
    smap.save(tmp_path / "m.h5")
    shutil.rmtree(spec.parent)
    entry, robot = prepare(str(tmp_path / "m.h5"), None)
    assert robot.digest == smap.robot_digest and len(entry.smap) == len(smap)
    r = readout(entry.smap, robot, np.array([0.3, -0.5, 0.1]))
    assert np.isfinite(r.det) and np.isfinite(r.clearance)
