"""The robot in the scene: spacecraft box, the arm's meshes (viser's URDF helper), end effector.

Scene tree (per client)::

    /robot/spacecraft            frame S, pose of the spacecraft in the world (free-floating)
    /robot/spacecraft/box        the spacecraft body, ``robot.model.base_size``, centred at S
    /robot/spacecraft/arm        frame of the arm's root link (``robot.model.T_S_root``)
    /robot/spacecraft/arm/...    the URDF's links (ViserUrdf, fixed base)
    /robot/spacecraft/ee         the end-effector frame (``robot.end_effector_pose``)

yourdfpy does not move floating joints, so the URDF stays fixed-base under ``/robot/spacecraft``
and the base motion is that frame's position and wxyz quaternion.
"""

from __future__ import annotations

import importlib.metadata
import threading
from functools import lru_cache, partial
from pathlib import Path
from typing import Any

import numpy as np
from viser import transforms as vtf

from app.logic.pose import BasePose, pose_from_matrix

_URDF_LOCK = threading.Lock()
"""yourdfpy's URDF object holds its configuration: one update at a time across clients."""

_LOAD_LOCK = threading.Lock()
"""One URDF load at a time (``load_urdf``: a second caller waits and gets the cached one)."""

_PACKAGE_PREFIX = "package://example-robot-data/robots/"


def _robots_folder() -> Path | None:
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    return Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))


def _filename_handler(fname: str, *, urdf_dir: Path) -> str:
    """Map ``package://example-robot-data/robots/...`` to the installed files."""
    import yourdfpy  # lazy: with trimesh about 0.9 s, loaded beside the server's start (preload_urdf)

    root = _robots_folder()
    if root is not None and fname.startswith(_PACKAGE_PREFIX):
        return str(root / fname[len(_PACKAGE_PREFIX):])
    return yourdfpy.filename_handler_magic(fname, dir=str(urdf_dir))


def load_urdf(path: str, visual: bool) -> Any:
    """The yourdfpy URDF with collision meshes (light, default) or visual meshes, cached.

    yourdfpy is imported here, not with this module: with trimesh it takes about 0.9 s,
    which the explorer spends on a background thread after it starts (``preload_urdf``)."""
    with _LOAD_LOCK:
        return _load_urdf(path, visual)


@lru_cache(maxsize=8)
def _load_urdf(path: str, visual: bool) -> Any:
    import yourdfpy  # lazy: with trimesh about 0.9 s, loaded beside the server's start (preload_urdf)

    handler = partial(_filename_handler, urdf_dir=Path(path).parent)
    return yourdfpy.URDF.load(path, build_scene_graph=visual, load_meshes=visual,
                              build_collision_scene_graph=not visual, load_collision_meshes=not visual,
                              filename_handler=handler)


def preload_urdf(path: str, visual: bool) -> threading.Thread:
    """Import yourdfpy and load the URDF on a daemon thread (the first session then finds it)."""
    thread = threading.Thread(target=load_urdf, args=(path, visual), name="smap-urdf", daemon=True)
    thread.start()
    return thread


def joint_value(joint: Any, values: dict[str, float]) -> float | None:
    """The value of a URDF joint at the actuated joints' ``values`` (a mimic joint follows
    its joint); None for a joint that does not move (fixed, floating, planar)."""
    if joint.type not in ("revolute", "prismatic", "continuous"):
        return None
    if joint.mimic is not None:
        return float(values.get(joint.mimic.joint, 0.0) * joint.mimic.multiplier + joint.mimic.offset)
    return float(values.get(joint.name, 0.0))


def joint_transform(joint: Any, values: dict[str, float]) -> np.ndarray:
    """(4, 4) the transform from a URDF joint's parent link to its child at the joint values
    ``values`` (name -> value of the actuated joints; a mimic joint follows its joint), as
    yourdfpy's forward kinematics computes it (``tests/app/test_robot_view.py``), without
    its scene graph: one joint at a time, no shared state."""
    origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=np.float64)
    x = joint_value(joint, values)
    if x is None:
        return origin
    axis = np.asarray(joint.axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    m = np.eye(4)
    if joint.type == "prismatic":
        m[:3, 3] = x * axis
    else:
        k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
        m[:3, :3] = np.eye(3) + np.sin(x) * k + (1.0 - np.cos(x)) * (k @ k)
    return origin @ m


class RobotView:
    """The robot of one client's scene."""

    def __init__(self, target: Any, robot: Any, *, visual: bool = False, color: tuple[int, int, int] = (215, 220, 230)):
        self.robot = robot
        self.target = target
        scene = target.scene
        self.base = scene.add_frame("/robot/spacecraft", show_axes=True, axes_length=0.35, axes_radius=0.01)
        size = np.asarray(robot.model.base_size, dtype=np.float64)
        self.box = scene.add_box("/robot/spacecraft/box", color=(170, 175, 190), dimensions=tuple(size))
        pos, wxyz = pose_from_matrix(np.asarray(robot.model.T_S_root))
        self.arm_root = scene.add_frame("/robot/spacecraft/arm", show_axes=False, position=pos, wxyz=wxyz)
        self._urdf = load_urdf(str(robot.urdf_path), visual)
        from viser.extras import ViserUrdf  # lazy: it imports yourdfpy

        with _URDF_LOCK:
            self.urdf = ViserUrdf(target, self._urdf, root_node_name="/robot/spacecraft/arm",
                                  load_meshes=visual, load_collision_meshes=not visual,
                                  mesh_color_override=color if visual else None,
                                  collision_mesh_color_override=None if visual else color)
        self.ee = scene.add_frame("/robot/spacecraft/ee", show_axes=True, axes_length=0.15, axes_radius=0.008)
        self._names = tuple(self._urdf.actuated_joint_names)
        # the joint frames ViserUrdf made: moved here one joint at a time, and only those that moved
        # (a slider moves one joint: two messages, not two per joint); another viser: its update_cfg
        joints, frames = getattr(self.urdf, "_joint_map_values", None), getattr(self.urdf, "_joint_frames", None)
        self._frames = list(zip(joints, frames)) if joints is not None and frames is not None else None
        self._scale = float(getattr(self.urdf, "_scale", 1.0))
        self._sent: dict[int, float | None] = {}
        """Per joint frame, the joint value last sent (None for a fixed joint)."""
        self._ee: tuple[bytes, np.ndarray, np.ndarray] | None = None
        self._base_sent: bytes | None = None

    def set_configuration(self, q: np.ndarray) -> None:
        """Move the arm and the end-effector frame to ``q`` (n,)."""
        cfg = self.robot.urdf_configuration(np.asarray(q, dtype=np.float64))
        values = np.array([cfg.get(name, 0.0) for name in self._names])
        p, r = self.end_effector(q)
        t = np.eye(4)
        t[:3, :3], t[:3, 3] = r, p
        pos, wxyz = pose_from_matrix(t)
        if self._frames is None:
            with _URDF_LOCK:
                self.urdf.update_cfg(values)
        else:
            named = dict(zip(self._names, values.tolist()))
            for k, (joint, frame) in enumerate(self._frames):
                x = joint_value(joint, named)
                if k in self._sent and self._sent[k] == x:
                    continue  # this joint did not move (a fixed joint: after its first pose)
                self._sent[k] = x
                t = joint_transform(joint, named)
                frame.wxyz = vtf.SO3.from_matrix(t[:3, :3]).wxyz
                frame.position = t[:3, 3] * self._scale
        self.ee.position = pos
        self.ee.wxyz = wxyz

    def end_effector(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``robot.end_effector_pose(q)``, computed once per configuration (the robot view and
        the gizmo draw the same pose)."""
        key = np.asarray(q, dtype=np.float64).tobytes()
        ee = self._ee
        if ee is None or ee[0] != key:
            p, r = self.robot.end_effector_pose(q)
            ee = self._ee = (key, p, r)
        return ee[1], ee[2]

    def set_base(self, pose: BasePose) -> None:
        key = np.concatenate([np.asarray(pose.position, dtype=np.float64), np.asarray(pose.wxyz, dtype=np.float64)]).tobytes()
        if key == self._base_sent:
            return  # not moved (a fixed base): no message
        self._base_sent = key
        self.base.position = pose.position
        self.base.wxyz = pose.wxyz
