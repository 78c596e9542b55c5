"""``smap certify``: output, --json fields, exit statuses, bad input (one line, status 2)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import smap_core
from smap_core.cli import main
from smap_core.cli.certify import CROSSES, FREE, UNDECIDED
from smap_core.resources import shipped

JOINTS = "panda_joint1,panda_joint2,panda_joint4,panda_joint5,panda_joint6,panda_joint7"
Q = "0.3,-0.5,-1.5,0.4,1.2,0"


def _csv(path, rows, header=JOINTS):
    path.write_text(header + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n")
    return str(path)


def _error(capsys, match):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("smap: error:") and match in err, err
    return err


def test_at_text_and_json(capsys):
    assert main(["certify", "spatial6", "--at", Q]) == 0
    out = capsys.readouterr().out
    assert "r_lo" in out and "rad certified" in out and "r_hi" in out
    assert main(["certify", "spatial6", "--at", Q, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {"r_lo", "r_hi", "seconds", "inside", "boxes"} <= set(doc)
    assert doc["r_lo"] > 0 and (doc["r_hi"] is None or doc["r_hi"] > doc["r_lo"])


def test_full_spends_the_budget(capsys):
    assert main(["certify", "spatial6", "--at", Q, "--json"]) == 0
    quick = json.loads(capsys.readouterr().out)
    assert main(["certify", "spatial6", "--at", Q, "--json", "--full"]) == 0
    full = json.loads(capsys.readouterr().out)
    assert quick["boxes"] <= full["boxes"] and quick["r_lo"] <= full["r_lo"]


def test_configs_json_one_object_per_row(tmp_path, capsys):
    rows = [[0.3, -0.5, -1.5, 0.4, 1.2, 0.0], [0.3, -0.5, -1.5, 0.4, 1.2, 5.0]]  # the second: outside the limits
    # columns in another order than the robot's: matched by name
    header = "panda_joint7,panda_joint1,panda_joint2,panda_joint4,panda_joint5,panda_joint6"
    path = _csv(tmp_path / "c.csv", [[r[5], *r[:5]] for r in rows], header)
    assert main(["certify", "spatial6", "--configs", path, "--json"]) == 0
    docs = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(docs) == 2 and docs[0]["q"] == rows[0]
    assert docs[0]["r_lo"] > 0 and docs[1]["inside"] is False and docs[1]["r_lo"] == 0.0 and docs[1]["r_hi"] is None


def test_path_exit_statuses(tmp_path, capsys):
    robot = smap_core.load_robot("spatial6")
    q = np.array([float(v) for v in Q.split(",")])
    free = _csv(tmp_path / "free.csv", [q, q + np.r_[0.05, 0, 0, 0, 0, 0]])
    assert main(["certify", "spatial6", "--path", free, "--margin", "0.02", "--json"]) == FREE
    doc = json.loads(capsys.readouterr().out)
    assert doc["verdict"] == "free" and doc["margin"] == 0.02 and doc["segment"] is None and doc["t"] is None
    assert "seconds" in doc
    c = smap_core.certify_clearance(robot, q)
    a, b = c.witness
    across = _csv(tmp_path / "across.csv", [q, b + 0.05 * (b - q)])
    assert main(["certify", "spatial6", "--path", across, "--margin", "0.01", "--json"]) == CROSSES
    doc = json.loads(capsys.readouterr().out)
    assert doc["verdict"] == "crosses" and doc["segment"] == 0 and 0 <= doc["t"] <= 1
    assert main(["certify", "spatial6", "--path", free, "--margin", "0.02", "--budget", "0"]) == UNDECIDED
    assert "UNDECIDED" in capsys.readouterr().out
    assert len({FREE, CROSSES, UNDECIDED, 2}) == 4


@pytest.mark.parametrize("args, match", [
    (["--at", "0.3,-0.5,-1.5"], "--at needs 6 values"),
    (["--at", "0.3,-0.5,-1.5,0.4,1.2,nan"], "NaN"),
    (["--at", "0.3,-0.5,-1.5,0.4,1.2,inf"], "NaN"),
    (["--at", Q, "--budget", "-3"], "--budget"),
    (["--at", Q, "--margin", "0.1"], "--margin belongs to --path"),
    (["--path", "p.csv", "--margin", "0.1", "--full"], "--full belongs to --at"),
    (["--at", Q, "--map", str(shipped("data") / "spatial7.h5")], "another robot"),
])
def test_bad_input(capsys, args, match):
    assert main(["certify", "spatial6", *args]) == 2
    _error(capsys, match)


@pytest.mark.parametrize("margin", ["0", "-0.1", "nan", "inf", "abc"])
def test_bad_margin(tmp_path, capsys, margin):
    path = _csv(tmp_path / "p.csv", [[0.3, -0.5, -1.5, 0.4, 1.2, 0.0]] * 2)
    assert main(["certify", "spatial6", "--path", path, f"--margin={margin}"]) == 2
    _error(capsys, "--margin must be a positive number")


@pytest.mark.parametrize("text, match", [
    (JOINTS + "\n0.3,-0.5,-1.5,0.4,1.2\n", "line 2: expected 6 values, got 5"),
    (JOINTS + "\n0.3,-0.5,-1.5,0.4,1.2,0\n0.3,-0.5,x,0.4,1.2,0\n", "line 3: not a number"),
    (JOINTS + "\n0.3,-0.5,-1.5,0.4,nan,0\n", "line 2: NaN or infinite"),
    ("a,b,c,d,e,f\n1,2,3,4,5,6\n", "the header must name the joints"),
    ("", "empty file"),
    (JOINTS + "\n", "no configuration after the header"),
])
def test_bad_rows_are_named(tmp_path, capsys, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    assert main(["certify", "spatial6", "--configs", str(path)]) == 2
    _error(capsys, match)


def test_path_needs_margin_and_two_rows(tmp_path, capsys):
    one = _csv(tmp_path / "one.csv", [[0.3, -0.5, -1.5, 0.4, 1.2, 0.0]])
    assert main(["certify", "spatial6", "--path", one, "--margin", "0.02"]) == 2
    _error(capsys, "at least 2 waypoints")
    assert main(["certify", "spatial6", "--path", one]) == 2
    _error(capsys, "--path needs --margin")
