"""The worked example of docs/robot-spec.md: a UR5 on a spacecraft with a tilted mount, against pinocchio.

The reference (``tests/pin_reference.py``, shared with the presets' tests) builds the same
robot in pinocchio from the spec's data only (URDF, masses, mount) and takes the mount's
rotation from pinocchio's own rpy convention, so a mistake in how smap applies
``mount_rpy`` (or the point mass, or the base inertia's frame) shows here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import smap_core
from smap_core.engine.compute import build_problem
from pin_reference import PinocchioRobot

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"
SPEC = EXAMPLES / "ur5-spacecraft.toml"


@pytest.fixture(scope="module")
def pair():
    return smap_core.load_robot(str(SPEC)), PinocchioRobot(str(SPEC))


def test_example_jacobian_matches_pinocchio(pair):
    robot, ref = pair
    q = np.random.default_rng(7).uniform(robot.lower, robot.upper, (300, robot.n))
    expected = np.array([ref.generalized_jacobian(x) for x in q])
    for method in ("eq8", "eq11", "generic"):
        J = robot.generalized_jacobian(q, method=method)
        assert np.max(np.abs(J - expected)) / max(1.0, np.max(np.abs(expected))) < 1e-9, method
    det_ref = np.linalg.det(expected)
    det = robot.det_generalized_jacobian(q)
    assert np.max(np.abs(det - det_ref) / np.maximum(np.abs(det_ref), 1e-12)) < 1e-7


def test_the_mount_rotation_matters(pair, tmp_path):
    """The example's rpy is not a no-op: the same arm mounted with rpy = 0 has another J* (and det J*)."""
    robot, _ = pair
    flat = tmp_path / "flat.toml"
    text = SPEC.read_text()
    assert "mount_rpy = [0.35, -0.6, 0.9]" in text
    flat.write_text(text.replace("mount_rpy = [0.35, -0.6, 0.9]", "mount_rpy = [0.0, 0.0, 0.0]"))
    other = smap_core.load_robot(str(flat))
    q = np.random.default_rng(8).uniform(robot.lower, robot.upper, (20, robot.n))
    det_a, det_b = robot.det_generalized_jacobian(q), other.det_generalized_jacobian(q)
    assert np.max(np.abs(det_a - det_b) / np.abs(det_a)) > 1e-3


def test_example_scenario_resolves_its_robot_beside_it():
    problem, frame = build_problem(str(EXAMPLES / "ur5-spacecraft-small.toml"))
    assert frame["robot"].joint_names[0] == "shoulder_pan_joint"
    assert problem.n_initial == 16 and not problem.searched[0] and not problem.searched[-1]
