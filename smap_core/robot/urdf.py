"""A small URDF reader: links' inertials and joints' origins, axes and limits.

Only what the dynamics needs is read (no meshes). Errors are one-line ``SmapError``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smap_core.errors import SmapError


@dataclass(frozen=True)
class UrdfInertial:
    mass: float
    T_link_com: np.ndarray
    """Pose of the inertial frame in the link frame. Shape: (4, 4)."""
    inertia: np.ndarray
    """Inertia about the CoM, in the inertial frame. Shape: (3, 3)."""


@dataclass(frozen=True)
class UrdfJoint:
    name: str
    type: str
    parent: str
    child: str
    T_parent_joint: np.ndarray
    """Joint frame in the parent link frame, at zero joint value. Shape: (4, 4)."""
    axis: np.ndarray
    """Unit axis in the joint frame. Shape: (3,)."""
    lower: float
    upper: float


@dataclass(frozen=True)
class UrdfRobot:
    name: str
    path: Path
    links: dict[str, UrdfInertial | None]
    joints: dict[str, UrdfJoint]

    def parent_joint(self, link: str) -> UrdfJoint | None:
        for joint in self.joints.values():
            if joint.child == link:
                return joint
        return None

    def path_between(self, root: str, tip: str) -> list[UrdfJoint]:
        """Joints from ``root`` down to ``tip``, in order."""
        chain: list[UrdfJoint] = []
        link = tip
        while link != root:
            joint = self.parent_joint(link)
            if joint is None:
                raise SmapError(f"link {tip!r} is not below link {root!r} in {self.path.name}")
            chain.append(joint)
            link = joint.parent
        return chain[::-1]


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z) to a rotation matrix."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def transform(xyz, rpy) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(np.asarray(rpy, dtype=float))
    T[:3, 3] = np.asarray(xyz, dtype=float)
    return T


def _floats(text: str | None, count: int, what: str) -> np.ndarray:
    if text is None:
        return np.zeros(count)
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        raise SmapError(f"malformed {what} {text!r} in URDF") from None
    if values.shape != (count,) or not np.all(np.isfinite(values)):
        raise SmapError(f"malformed {what} {text!r} in URDF: expected {count} finite numbers")
    return values


def _origin(element: ET.Element | None, what: str) -> np.ndarray:
    if element is None:
        return np.eye(4)
    return transform(_floats(element.get("xyz"), 3, f"{what} xyz"), _floats(element.get("rpy"), 3, f"{what} rpy"))


def _limits(limit: ET.Element | None, joint: str, path: Path) -> tuple[float, float]:
    """``(lower, upper)`` of a joint's ``<limit>`` (infinite where absent); NaN or lower > upper refused."""
    if limit is None:
        return -np.inf, np.inf
    values = []
    for key, default in (("lower", "-inf"), ("upper", "inf")):
        text = limit.get(key, default)
        try:
            value = float(text)
        except ValueError:
            raise SmapError(f"malformed URDF {path}: joint {joint!r} has a non-numeric {key} limit {text!r}") from None
        if np.isnan(value):
            raise SmapError(f"malformed URDF {path}: joint {joint!r} has a NaN {key} limit")
        values.append(value)
    if values[0] > values[1]:
        raise SmapError(f"malformed URDF {path}: joint {joint!r} has lower limit {values[0]:g} > upper limit {values[1]:g}")
    return values[0], values[1]


def read_urdf(path: str | Path) -> UrdfRobot:
    """Parse a URDF file; a missing or malformed file raises ``SmapError``."""
    path = Path(path)
    if not path.is_file():
        raise SmapError(f"URDF file not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise SmapError(f"malformed URDF {path}: {exc}") from None
    if root.tag != "robot":
        raise SmapError(f"malformed URDF {path}: root element is <{root.tag}>, expected <robot>")
    links: dict[str, UrdfInertial | None] = {}
    for link in root.findall("link"):
        name = link.get("name")
        if not name:
            raise SmapError(f"malformed URDF {path}: a <link> has no name")
        inertial = link.find("inertial")
        if inertial is None:
            links[name] = None
            continue
        mass_el, inertia_el = inertial.find("mass"), inertial.find("inertia")
        if mass_el is None or inertia_el is None:
            raise SmapError(f"malformed URDF {path}: link {name!r} has an <inertial> without mass or inertia")
        try:
            mass = float(mass_el.get("value", "nan"))
            ixx, ixy, ixz, iyy, iyz, izz = (float(inertia_el.get(k, "nan")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))
        except ValueError:
            raise SmapError(f"malformed URDF {path}: link {name!r} has a non-numeric inertial") from None
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        if not (np.isfinite(mass) and mass >= 0 and np.all(np.isfinite(inertia))):
            raise SmapError(f"malformed URDF {path}: link {name!r} has an invalid mass or inertia")
        links[name] = UrdfInertial(mass, _origin(inertial.find("origin"), f"link {name} inertial origin"), inertia)
    joints: dict[str, UrdfJoint] = {}
    for joint in root.findall("joint"):
        name, kind = joint.get("name"), joint.get("type")
        parent, child = joint.find("parent"), joint.find("child")
        if not name or kind is None or parent is None or child is None:
            raise SmapError(f"malformed URDF {path}: a <joint> lacks a name, type, parent or child")
        axis = _floats(joint.find("axis").get("xyz") if joint.find("axis") is not None else "1 0 0", 3, f"joint {name} axis")
        if kind != "fixed":
            norm = np.linalg.norm(axis)
            if norm == 0:
                raise SmapError(f"malformed URDF {path}: joint {name!r} has a zero axis")
            axis = axis / norm
        lower, upper = _limits(joint.find("limit"), name, path)
        if kind == "continuous":
            lower, upper = -np.pi, np.pi
        joints[name] = UrdfJoint(
            name=name,
            type=kind,
            parent=parent.get("link", ""),
            child=child.get("link", ""),
            T_parent_joint=_origin(joint.find("origin"), f"joint {name} origin"),
            axis=axis,
            lower=lower,
            upper=upper,
        )
    return UrdfRobot(name=root.get("name", path.stem), path=path, links=links, joints=joints)
