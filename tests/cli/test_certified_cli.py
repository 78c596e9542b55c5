"""``smap query`` / ``smap segment`` say only what is certified; a map keeps its robot spec."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from smap_core.cli import main
from smap_core.maps.smap import SMap, load_map, synthetic_map

ROOT = Path(__file__).resolve().parents[2]
SPATIAL6 = str(ROOT / "data" / "spatial6.h5")
SEG = ["--from=-2.401,-0.9279,-0.6664,0.4761,0.3374,-0.3875", "--to=-2.401,-0.9279,-1.6337,0.4761,0.3374,-0.3875"]


def test_segment_leaving_the_search_box_exits_3_and_names_the_face(capsys) -> None:
    assert main(["segment", SPATIAL6, *SEG]) == 3
    out = capsys.readouterr().out
    assert "free" not in out
    assert "LEAVES the search box at t = 0 through the panda_joint1 lower face" in out
    assert "nothing is certified" in out


def test_segment_statuses(tmp_path, capsys) -> None:
    smap = synthetic_map(3, epsilon=0.1)
    path = tmp_path / "m.h5"
    smap.save(path)
    # free, inside the box
    a, b = np.array([0.9, 0.9, 0.9]), np.array([0.95, 0.85, 0.9])
    assert not smap.segment_intersects(a, b)
    assert main(["segment", str(path), "--from", "0.9,0.9,0.9", "--to", "0.95,0.85,0.9"]) == 0
    assert "free: the segment meets no box and stays in the search box" in capsys.readouterr().out
    # meets the map, inside the box: status 0 as smap segment always gave it, the output says so
    assert main(["segment", str(path), "--from", "0.9,0.5,0.5", "--to", "0.1,0.5,0.5"]) == 0
    assert "INTERSECTS" in capsys.readouterr().out
    # leaves through a face at t = 0.5, meeting no box
    assert main(["segment", str(path), "--from", "0.9,0.8,0.5", "--to", "0.9,1.2,0.5"]) == 3
    out = capsys.readouterr().out
    assert "LEAVES the search box at t = 0.5 through the joint2 upper face (1)" in out
    # leaves and meets the map: 3, both said
    assert main(["segment", str(path), "--from", "0.9,0.5,0.5", "--to=-0.5,0.5,0.5"]) == 3
    out = capsys.readouterr().out
    assert "INTERSECTS" in out and "LEAVES" in out and "joint1 lower face" in out
    # bad input stays 2
    assert main(["segment", str(path), "--from", "0.9,0.5", "--to", "0.1,0.5,0.5"]) == 2
    help_text = capsys.readouterr()
    assert "smap: error:" in help_text.err


def test_query_near_a_face_prints_clearance_beside_the_paper_distance(capsys) -> None:
    assert main(["query", SPATIAL6, "--q=0.01,-0.53,-0.32,0.15,1.56,0"]) == 0
    out = capsys.readouterr().out
    assert "exact 0.0726991 rad" in out  # the paper's distance, still reported
    line = next(l for l in out.splitlines() if l.startswith("clearance"))
    value = float(line.split()[1])
    assert value <= 0.0064 and value == pytest.approx(0.0058407, abs=1e-6)
    assert "certified" in line and "panda_joint4 upper face" in line


def test_query_outside_the_search_box(capsys) -> None:
    q = "--q=-2.401,-0.9279,-0.6664,0.4761,0.3374,-0.3875"
    assert main(["query", SPATIAL6, q]) == 3
    out = capsys.readouterr().out
    line = next(l for l in out.splitlines() if l.startswith("clearance"))
    assert line.startswith("clearance    0 rad: outside the search box: nothing is certified")
    assert "panda_joint1" in line


def test_query_with_another_robot_prints_only_the_error(capsys) -> None:
    assert main(["query", SPATIAL6, "--q=0.01,-0.53,-0.32,0.15,1.56,0", "--robot", "planar3"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("smap: error: robot 'planar3'") and "not the map's robot" in err[0]


def test_plan_prints_and_writes_the_clearance(tmp_path, capsys) -> None:
    smap = synthetic_map(3, epsilon=0.05)
    path = tmp_path / "m.h5"
    smap.save(path)
    out = tmp_path / "run.csv"
    assert main(["plan", str(path), "--q0", "0.9,0.5,0.5", "--cost", "joint:2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "c_s [rad]" in text and "certified clearance" in text
    rows = [line.split(",") for line in out.read_text().splitlines()]
    assert rows[0][-2:] == ["clearance", "sigma_min"]  # appended columns: older ones keep their places
    last = rows[-1]
    assert float(last[-2]) >= 0.03 and float(last[-2]) == pytest.approx(float(last[7]), abs=1e-9)  # joint2's face
    assert last[-1] == "nan"  # a synthetic map: no robot


# ----------------------------------------------------------------------------- embedded robot spec


def _tiny_map(spec: Path, out: Path) -> SMap:
    from smap_core.engine.compute import compute_map

    smap = compute_map(robot=str(spec), lower=[-1.5, -1.5, -0.7], upper=[1.5, 1.5, 0.7], epsilon=0.4,
                       initial_splits=3, workers=1)
    smap.save(out)
    return smap


def test_a_map_keeps_its_robot_spec_when_the_spec_file_is_deleted(tmp_path, capsys) -> None:
    from smap_core.robot.robot import load_robot

    spec = tmp_path / "copy" / "arm.toml"
    spec.parent.mkdir()
    shutil.copy(ROOT / "assets" / "robots" / "planar3.toml", spec)
    smap = _tiny_map(spec, tmp_path / "m.h5")
    assert smap.robot == str(spec) and smap.robot_spec["toml"] == spec.read_text()
    digest = load_robot(str(spec)).digest
    q = "--q=0.3,0.2,0.1"
    assert main(["query", str(tmp_path / "m.h5"), q]) == 0
    with_file = capsys.readouterr().out
    shutil.rmtree(spec.parent)
    loaded = load_map(tmp_path / "m.h5")
    assert loaded.robot_spec is not None and loaded.robot_spec["toml"] == smap.robot_spec["toml"]
    assert main(["query", str(tmp_path / "m.h5"), q]) == 0
    without = capsys.readouterr().out
    det = next(l for l in with_file.splitlines() if l.startswith("det J*"))
    assert det in without.splitlines() and "unavailable" not in det
    assert "spec embedded in the map" in without
    from smap_core.maps.robot_spec import map_robot

    robot, note = map_robot(loaded)
    assert robot.digest == digest == loaded.robot_digest and note


def test_the_embedded_urdf_stands_in_for_a_deleted_one(tmp_path, capsys) -> None:
    from smap_core.robot.robot import load_robot

    planar = load_robot("planar3")
    folder = tmp_path / "robot"
    folder.mkdir()
    shutil.copy(planar.urdf_path, folder / "panda.urdf")
    text = (ROOT / "assets" / "robots" / "planar3.toml").read_text()
    text = text.replace('urdf = "erd:panda_description/urdf/panda.urdf"', 'urdf = "panda.urdf"')
    assert 'urdf = "panda.urdf"' in text
    (folder / "relative.toml").write_text(text)
    smap = _tiny_map(folder / "relative.toml", tmp_path / "m.h5")
    assert smap.robot_spec["urdf_reference"] == "panda.urdf"
    shutil.rmtree(folder)  # spec and URDF gone
    assert main(["query", str(tmp_path / "m.h5"), "--q=0.3,0.2,0.1"]) == 0
    out = capsys.readouterr().out
    assert "det J*       unavailable" not in out and "spec embedded in the map" in out
    lo = np.maximum(smap.search_lower, planar.lower)
    hi = np.minimum(smap.search_upper, planar.upper)
    starts = np.random.default_rng(0).uniform(lo, hi, (400, 3))
    q0 = starts[int(np.argmax(smap.clearance(starts)))]
    assert float(smap.clearance(q0)) > 0.05
    assert main(["plan", str(tmp_path / "m.h5"), f"--q0={','.join(map(str, q0))}", "--max-iter", "2"]) == 0
    assert "det J* unavailable" not in capsys.readouterr().out


def test_older_maps_without_a_spec_still_load(tmp_path, capsys) -> None:
    old = load_map(ROOT / "data" / "planar3.h5")  # written before maps embedded their spec
    assert old.robot_spec is None
    smap = synthetic_map(3, epsilon=0.1)
    smap.save(tmp_path / "s.h5")
    assert load_map(tmp_path / "s.h5").robot_spec is None
    assert main(["query", str(tmp_path / "s.h5"), "--q=0.9,0.5,0.5"]) == 0
    assert "det J*       unavailable: the map names no robot" in capsys.readouterr().out
