"""The planner over the whole robot: every step certified by the path certificate (no map,
or the coarse whole-robot map as a cache), and ``compare_plans``."""

from __future__ import annotations

import numpy as np
import pytest
from pin_reference import PinocchioRobot

import smap_core
from smap_core import SmapError, certify_path
from smap_core.cli import main
from smap_core.maps.planner import PlanComparison, compare_plans
from smap_core.maps.planner import plan as map_plan
from smap_core.resources import shipped

Q0 = np.array([0.3, -0.5, -1.5, 0.4, 1.2, 0.0])


@pytest.fixture(scope="module")
def robot():
    return smap_core.load_robot("spatial6")


@pytest.fixture(scope="module")
def run(robot):
    return smap_core.plan(None, robot, Q0, cost="joint:1", delta=0.02, max_iter=12)


def test_plan_without_a_map_certifies_every_step(robot, run):
    assert run.verify == "certificate" and run.nit >= 3
    assert run.costs[-1] < run.costs[0]
    assert run.certificate is not None and run.certificate.verdict == "free" and run.margin == 0.02
    assert np.all((run.iterates >= robot.lower) & (run.iterates <= robot.upper))
    # each step again, independently of the planner's own bookkeeping
    for a, b in zip(run.iterates[:-1], run.iterates[1:]):
        assert certify_path(robot, np.stack([a, b]), margin=0.02).verdict == "free"


def test_certified_steps_have_no_pinocchio_sign_change(run):
    ref = PinocchioRobot("spatial6")
    t = np.linspace(0.0, 1.0, 40)
    pts = (run.iterates[:-1, None] + t[None, :, None] * np.diff(run.iterates, axis=0)[:, None]).reshape(-1, 6)
    assert len({np.sign(ref.det_generalized_jacobian(p)) for p in pts}) == 1


def test_plan_with_the_whole_robot_map(robot):
    smap = smap_core.load_map(shipped("data") / "spatial6-full.h5")
    res = smap_core.plan(smap, robot, Q0, cost="joint:1", delta=0.02, max_iter=4, verify="certificate")
    assert res.verify == "certificate" and res.certificate.verdict == "free" and res.nit >= 1
    assert res.clearances.shape == (len(res.iterates),)


def test_map_only_verification_stays(robot):
    with pytest.raises(SmapError, match="needs a map"):
        smap_core.plan(None, robot, Q0, verify="map")
    with pytest.raises(SmapError, match="needs the path certificate"):
        map_plan(None, robot, Q0, verify="certificate")
    with pytest.raises(SmapError, match="verify must be"):
        smap_core.plan(None, robot, Q0, verify="boxes")


def test_start_too_close_is_refused(robot):
    c = smap_core.certify_clearance(robot, Q0)
    a, _ = c.witness
    with pytest.raises(SmapError, match="not certified at clearance"):
        smap_core.plan(None, robot, a, delta=0.02)


def test_compare_plans(robot):
    both = compare_plans(None, robot, Q0, planner=smap_core.plan, cost="joint:1", delta=0.02, max_iter=6, beta_max=0.25)
    assert isinstance(both, PlanComparison) and both.plan.verify == "certificate"
    assert both.baseline is not None and both.crossings.shape == (both.baseline.nit,)
    assert both.notion == "det" and both.n_crossings == int(both.crossings.sum())
    alone = compare_plans(None, robot, Q0, planner=smap_core.plan, baseline=False, cost="joint:1", max_iter=2)
    assert alone.baseline is None and alone.crossings is None and alone.note


def test_cli_plan_without_a_map(tmp_path, capsys):
    out = tmp_path / "p.json"
    args = ["plan", "--robot", "spatial6", "--q0", ",".join(map(str, Q0)), "--cost", "joint:1", "--delta", "0.02",
            "--max-iter", "4", "--baseline", "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "certified planner" in text and "path certificate: free, margin 0.02" in text
    assert "manipulability baseline" in text and "steps across det J* = 0" in text
    import json

    doc = json.loads(out.read_text())
    assert doc["certified"]["certificate"]["verdict"] == "free" and doc["certified"]["margin"] == 0.02
    assert main(["plan", "--q0", ",".join(map(str, Q0))]) == 2
    assert "--robot" in capsys.readouterr().err
    assert main(["plan", "--robot", "spatial6", "--verify", "map", "--q0", ",".join(map(str, Q0))]) == 2
    assert "needs a map" in capsys.readouterr().err
