"""The explorer's logic on a redundant arm (spatial7, J* 6x7, a map of rank J* < 6), no browser:
the readout, resolved-rate steps through a 6x7 J*, the start configuration, and the review export."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pin_reference import PinocchioRobot
from scipy.spatial.transform import Rotation
from seven_map import START

import smap_core
from app.logic.configuration import joint_bounds, start_configuration
from app.logic.readout import readout
from app.logic.slice_state import default_axes
from smap_core.robot.resolved_rate import resolved_rate_step


def test_readout_shows_sigma_min_for_a_rank_map(seven_map) -> None:
    robot, smap = seven_map
    r = readout(smap, robot, START)
    J = PinocchioRobot("spatial7").generalized_jacobian(START)
    sv = np.linalg.svd(J, compute_uv=False)
    assert r.singularity == "rank" and np.isnan(r.det)
    assert r.sigma_min == pytest.approx(sv[-1], rel=1e-9)
    assert r.manipulability == pytest.approx(np.sqrt(np.linalg.det(J @ J.T)), rel=1e-7)
    assert r.measure == ("sigma_min J*", r.sigma_min)
    md = r.markdown()
    assert f"| sigma_min J* | `{sv[-1]:.4e}` |" in md
    assert "| manipulability sqrt(det J* J*^T) |" in md and "| det J* |" not in md
    assert r.distance_exact == pytest.approx(float(smap.distance(START)))


def test_readout_of_a_square_jacobian_is_unchanged() -> None:
    robot = smap_core.load_robot("spatial6")
    q = np.array([0.1, -0.5, -1.2, 0.2, 1.5, 0.3])
    r = readout(None, robot, q)
    det = float(robot.det_generalized_jacobian(q))
    assert r.singularity == "det" and r.det == det and r.manipulability == abs(det)
    assert r.measure == ("det J*", det)
    assert f"| det J* | `{det:+.4e}` |" in r.markdown() and "sigma_min J*" not in r.markdown()
    assert r.sigma_min == pytest.approx(float(robot.sigma_min(q)))


def test_sliders_and_slice_axes_of_a_seven_joint_map(seven_map) -> None:
    robot, smap = seven_map
    lo, hi = joint_bounds(robot, smap)
    assert lo.shape == (7,) and lo[6] == hi[6] == 0.0  # the held joint
    np.testing.assert_array_equal(lo[:6], smap.search_lower[:6])
    q = start_configuration(robot, smap)
    assert float(smap.distance(q)) >= 0.06 and q[6] == 0.0
    assert default_axes(smap, 7) == (0, 1, 2)


@pytest.mark.parametrize("mask", [None, [True] * 6 + [False]])
def test_resolved_rate_through_a_6x7_jacobian(mask) -> None:
    robot = smap_core.load_robot("spatial7")
    q = np.array(START)
    nu = 1e-4 * np.array([1.0, -0.5, 0.3, 0.2, 0.1, -0.4])
    step = resolved_rate_step(robot, q, nu, 0.0, mask=mask)
    J = step.jacobian
    assert J.shape == (6, 7) and np.isnan(step.det)
    move = np.ones(7, bool) if mask is None else np.array(mask)
    assert np.all(step.dq[~move] == 0.0)
    np.testing.assert_allclose(J @ step.dq, nu, atol=1e-12)  # the exact solution (full row rank)
    # minimum norm: dq lies in the row space of the moving columns
    Jm = J[:, move]
    y = np.linalg.lstsq(Jm.T, step.dq[move], rcond=None)[0]
    np.testing.assert_allclose(Jm.T @ y, step.dq[move], atol=1e-12)
    # the end effector (spacecraft moving as eq. 6 says) moves by nu to first order: the error is quadratic
    errors = []
    for scale in (1.0, 0.1):
        dq = resolved_rate_step(robot, q, scale * nu, 0.0, mask=mask).dq
        errors.append(np.linalg.norm(_moved(robot, q, dq) - scale * nu))
    assert errors[1] < 0.02 * errors[0] and errors[0] < 0.05 * np.linalg.norm(nu)


def _moved(robot, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """The end effector's motion (v, w) in S from q to q + dq, the spacecraft moved by eq. 6 (midpoint rule)."""
    p0, R0 = robot.end_effector_pose(q)
    p1, R1 = robot.end_effector_pose(q + dq)
    nu_b = robot.base_twist(q + 0.5 * dq, dq)
    Rb = Rotation.from_rotvec(nu_b[3:]).as_matrix()
    return np.concatenate([nu_b[:3] + Rb @ p1 - p0, Rotation.from_matrix(Rb @ R1 @ R0.T).as_rotvec()])


def test_review_export_of_a_rank_map(seven_map, tmp_path) -> None:
    from app.review.writer import write_review

    robot, smap = seven_map
    out = write_review(smap, robot, tmp_path / "review", q0=START, axes=(3, 4, 5),
                       plan={"cost": "joint:4", "max_iter": 20}, map_name="spatial7-small")
    assert {"index.html", "fig2.png", "fig3.png", "fig4.png", "scene.viser"} <= set(out.files)
    page = (out.folder / "index.html").read_text()
    assert "rank J* &lt; 6" in page and "through the map (rank J* &lt; 6)" in page
    assert "across det J* = 0" not in page
    meta = json.loads((out.folder / "review.json").read_text())
    assert meta["axes"] == [3, 4, 5] and meta["plan"] is True
