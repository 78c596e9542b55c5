"""The robot view moves the URDF's joint frames itself: the same transforms as yourdfpy's
forward kinematics, and messages only for the frames that moved."""

from __future__ import annotations

import numpy as np
import pytest

import smap_core
from app.scene.robot_view import RobotView, joint_transform, load_urdf


@pytest.mark.parametrize("name", ["spatial6", "spatial7", "planar3"])
def test_joint_transforms_match_yourdfpy(name: str) -> None:
    robot = smap_core.load_robot(name)
    urdf = load_urdf(str(robot.urdf_path), False)
    names = list(urdf.actuated_joint_names)
    rng = np.random.default_rng(3)
    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    for _ in range(10):
        q = lo + (hi - lo) * rng.random(robot.n)
        cfg = robot.urdf_configuration(q)
        values = np.array([cfg.get(n, 0.0) for n in names])
        urdf.update_cfg(values)
        named = dict(zip(names, values.tolist()))
        for joint in urdf.robot.joints:
            ref = urdf.get_transform(joint.child, joint.parent, collision_geometry=True)
            assert np.allclose(joint_transform(joint, named), ref, atol=1e-12), joint.name


class _Frame:
    """Counts the messages a frame handle would send."""

    def __init__(self, log: list):
        self._log = log

    def __setattr__(self, key: str, value) -> None:
        if not key.startswith("_"):
            self._log.append(key)
        object.__setattr__(self, key, value)


def test_only_the_moved_joint_frames_are_sent() -> None:
    robot = smap_core.load_robot("spatial6")
    view = RobotView.__new__(RobotView)  # the view's state without a viser scene
    urdf = load_urdf(str(robot.urdf_path), False)
    log: list = []
    view.robot, view._names, view._scale, view._sent, view._ee = robot, tuple(urdf.actuated_joint_names), 1.0, {}, None
    view._frames = [(j, _Frame(log)) for j in urdf.robot.joints]
    view.ee = _Frame([])
    q = 0.5 * (np.asarray(robot.lower) + np.asarray(robot.upper))
    view.set_configuration(q)
    first = len(log)
    assert first == 2 * len(view._frames)
    log.clear()
    view.set_configuration(q)
    assert log == []  # nothing moved
    q2 = q.copy()
    q2[3] += 0.1
    view.set_configuration(q2)
    assert log == ["wxyz", "position"]  # one joint moved: its frame only
