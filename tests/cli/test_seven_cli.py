"""``smap info / query / segment / plan / figure`` on a 7-joint map of rank J* < 6 (spatial7).

In process (``smap_core.cli.main``) on the sampled map of ``tests/seven_map.py``; the
numbers printed are checked against the robot (sigma_min, manipulability) and the map.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from seven_map import START

from smap_core.cli import main
from smap_core.maps.smap import load_map

Q = ",".join(repr(float(v)) for v in START)
INSIDE = "0.4,-1.0,0.0,-0.4,0.08,0.9,0.0"


def _error(capsys, match: str) -> None:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("smap: error:") and match in lines[0], err
    assert "Traceback" not in err


def test_info_names_the_singular_set(seven_map_path, capsys) -> None:
    assert main(["info", str(seven_map_path)]) == 0
    out = capsys.readouterr().out
    assert "singularity rank J* < 6 ('rank')" in out
    assert "panda_joint7" in out and "held" in out
    assert main(["info", "spatial7", "--q", Q]) == 0
    out = capsys.readouterr().out
    from smap_core import load_robot

    robot = load_robot("spatial7")
    assert "J* is 6x7" in out and "singularity rank J* < 6" in out and "det J*  " not in out
    assert f"sigma_min J* {float(robot.sigma_min(START)):.6e}" in out
    assert f"{float(robot.manipulability(START)):.6e}" in out
    assert main(["info", "spatial6"]) == 0
    assert "singularity det J* = 0 ('det')" in capsys.readouterr().out


def test_query_prints_sigma_min(seven_map, seven_map_path, capsys) -> None:
    robot, smap = seven_map
    assert main(["query", str(seven_map_path), "--q", Q]) == 0
    out = capsys.readouterr().out
    assert f"sigma_min J* {float(robot.sigma_min(START)):.6e}" in out and "\ndet J*" not in out
    assert f"distance     exact {float(smap.distance(START)):.6g} rad" in out
    assert main(["query", str(seven_map_path), "--q", "1,2,3"]) == 2
    _error(capsys, "--q needs 7 values")


def test_segment_on_a_rank_map(seven_map_path, capsys) -> None:
    down = "0.4,-1.0,0.0,-0.5,0.08,0.9,0.0"
    assert main(["segment", str(seven_map_path), "--from", Q, "--to", down]) == 0
    assert "INTERSECTS the map" in capsys.readouterr().out
    assert main(["segment", str(seven_map_path), "--from", Q, "--to", "0.45,-1.0,0.0,-0.27,0.08,0.9,0.0"]) == 0
    assert "free: the segment meets no box" in capsys.readouterr().out
    assert main(["segment", str(seven_map_path), "--from", Q, "--to", "0.4,-1.0,0.0,-0.2,0.08,0.9,0.0"]) == 3
    assert "LEAVES the search box" in capsys.readouterr().out


def test_plan_with_the_baseline(seven_map, seven_map_path, tmp_path, capsys) -> None:
    robot, smap = seven_map
    out = tmp_path / "run.json"
    assert main(["plan", str(seven_map_path), "--q0", Q, "--cost", "joint:4", "--baseline", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "sigma_min J*" in text and "det J* " not in text.replace("det J* J*^T", "")
    line = next(ln for ln in text.splitlines() if "steps through the map's boxes" in ln)
    doc = json.loads(out.read_text())
    base = np.array(doc["manipulability"]["iterates"])
    crossed = int(np.count_nonzero(smap.segment_intersects(base[:-1], base[1:])))
    assert crossed >= 1 and f"(exact segment test): {crossed};" in line
    it = np.array(doc["smap"]["iterates"])
    np.testing.assert_allclose(doc["smap"]["sigma_mins"], robot.sigma_min(it), rtol=1e-12)
    assert all(v is None for v in doc["smap"]["dets"])
    csv = tmp_path / "run.csv"
    assert main(["plan", str(seven_map_path), "--q0", Q, "--cost", "joint:4", "--out", str(csv)]) == 0
    header, first = csv.read_text().splitlines()[:2]
    assert header.endswith("panda_joint7,clearance,sigma_min")
    assert float(first.split(",")[-1]) == pytest.approx(float(robot.sigma_min(START)), rel=1e-12)
    capsys.readouterr()
    assert main(["plan", str(seven_map_path), "--q0", INSIDE]) == 2
    _error(capsys, "lies inside the map")
    assert main(["plan", str(seven_map_path), "--q0", "0,0,0,0,0,0"]) == 2
    _error(capsys, "--q0 needs 7 values")


@pytest.mark.parametrize("kind, extra", [
    ("fig2", ["--x", "4", "--y", "5"]),
    ("fig3", ["--x", "4", "--y", "6", "--at", "1=0.4,2=-1,3=0,5=0.02"]),
    ("fig4", ["--x", "4", "--y", "1", "--q0", Q, "--cost", "joint:4"]),
])
def test_figures(seven_map_path, tmp_path, capsys, kind: str, extra: list[str]) -> None:
    png = tmp_path / f"{kind}.png"
    assert main(["figure", kind, str(seven_map_path), "--out", str(png), *extra]) == 0
    text = capsys.readouterr().out
    assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 1000
    if kind == "fig4":
        assert "step(s) through the map (rank J* < 6)" in text and "det J*" not in text


def test_figure_errors(seven_map_path, tmp_path, capsys) -> None:
    assert main(["figure", "fig2", str(seven_map_path), "--x", "8", "--out", str(tmp_path / "f.png")]) == 2
    _error(capsys, "x joint must be 1..7")
    assert main(["figure", "fig3", str(seven_map_path), "--at", "9=0.1", "--out", str(tmp_path / "f.png")]) == 2
    _error(capsys, "--at joint numbers are 1..7")
    assert main(["figure", "fig4", str(seven_map_path), "--q0", INSIDE, "--out", str(tmp_path / "f.png")]) == 2
    _error(capsys, "lies inside the map")
    assert load_map(seven_map_path).singularity == "rank"
