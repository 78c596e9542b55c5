"""The free-floating robot as data: a TOML spec plus a URDF, reduced to a frozen chain model.

A spec (``assets/robots/*.toml``) names the spacecraft (mass, inertia about its CoM in
its body frame ``S``, where the arm's root link is mounted, how the base may move) and
the arm (a URDF, its root link and end-effector link, which joints are free and which are
locked at what value, extra point masses). ``build_model`` turns it into ``ChainModel``:
``n + 1`` rigid bodies (body 0 is the spacecraft with everything rigidly attached to it;
body ``k`` is what free joint ``k`` moves, with locked joints and fixed links merged in).

Body ``k``'s frame is the frame of free joint ``k`` after its rotation; body 0's frame is
``S``. With ``Rot(a, q)`` the rotation by ``q`` about the unit axis ``a``::

    T_S_body[k] = T_S_body[k-1] @ T_fixed[k-1] @ Rot(axes[k-1], q[k-1])
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import math
import tomllib
import warnings
from functools import cached_property
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from smap_core.errors import SmapError
from smap_core.resources import shipped
from smap_core.robot.urdf import UrdfJoint, UrdfRobot, read_urdf, transform

ASSETS = shipped("assets")
"""Robot specs and scenarios: ``assets/`` of the source tree or of the installed package."""
PRESETS_DIR = ASSETS / "robots"

Motion = Literal["spatial", "planar-xz"]
PLANAR_XZ_INDICES = (0, 2, 4)
"""Rows/columns (v_x, v_z, w_y) of a twist ``(v, w)`` for a base moving in its x-z plane."""


@dataclass(frozen=True)
class ChainModel:
    """A serial chain of ``n`` free revolute joints on a free-floating base."""

    name: str
    source: str
    """Preset name or spec path, as the user gave it."""
    urdf_path: Path
    joint_names: tuple[str, ...]
    lower: np.ndarray
    """Joint limits of the free joints. Shape: (n,)."""
    upper: np.ndarray
    motion: Motion
    masses: np.ndarray
    """Body masses, body 0 = spacecraft and what is rigidly fixed to it. Shape: (n+1,)."""
    coms: np.ndarray
    """Body CoMs in the body frames. Shape: (n+1, 3)."""
    inertias: np.ndarray
    """Body inertias about their CoMs, body-frame axes. Shape: (n+1, 3, 3)."""
    Ts_prev_joint: np.ndarray
    """Free joint ``k``'s frame (before rotation) in body ``k``'s parent frame. Shape: (n, 4, 4)."""
    axes: np.ndarray
    """Joint axes in the joint frames. Shape: (n, 3)."""
    T_last_ee: np.ndarray
    """End-effector frame in the last body's frame. Shape: (4, 4)."""
    locked: dict[str, float]
    T_S_root: np.ndarray
    """The arm's root link in ``S``. Shape: (4, 4)."""
    root_link: str
    end_effector: str
    base_size: np.ndarray
    digest: str
    """sha256 of the robot description, its numbers to ``DIGEST_DECIMALS`` decimals
    (:func:`description_digest`): the same on every machine."""
    spec: dict = field(repr=False)
    exact_digest: str = ""
    """sha256 of the same description with every float64 bit (the digest of maps written
    before the digest rounded; machines whose libm or BLAS round differently disagree on it)."""
    beyond_joint_limits: bool = False
    """``arm.beyond_joint_limits``: search regions may leave the URDF joint limits (not in the digest)."""

    @property
    def n(self) -> int:
        return len(self.joint_names)

    @property
    def task_dim(self) -> int:
        return 6 if self.motion == "spatial" else 3

    @cached_property
    def axis_bases(self) -> tuple[np.ndarray, np.ndarray]:
        """``(U, V)``: unit vectors completing each joint axis to a right-handed basis. Shapes: (n, 3).
        Computed once per model (the model is immutable), as ``rot_terms``."""
        return _axis_bases(self.axes)

    @cached_property
    def rot_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Constants ``(A0, A1, A2)`` with ``R_fixed[k] @ Rot(axes[k], q) = A0 + cos q A1 + sin q A2``.

        From Rodrigues' formula ``Rot(a, q) = I + sin q K + (1 - cos q) K^2`` with ``K = skew(a)``.
        Shape: each (n, 3, 3).
        """
        K = skew_matrix(self.axes)
        K2 = K @ K
        R = self.Ts_prev_joint[:, :3, :3]
        return R @ (np.eye(3) + K2), -(R @ K2), R @ K


def _axis_bases(axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit ``u, v`` per axis ``a`` with ``(u, v, a)`` right-handed orthonormal. Shapes: (n, 3)."""
    U, V = np.zeros_like(axes), np.zeros_like(axes)
    for k, a in enumerate(axes):
        e = np.eye(3)[np.argmin(np.abs(a))]
        u = np.cross(a, e)
        U[k] = u / np.linalg.norm(u)
        V[k] = np.cross(a, U[k])
    return U, V


def skew_matrix(v: np.ndarray) -> np.ndarray:
    """``skew(v) @ w == cross(v, w)`` for float arrays. Shape: (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    K = skew_matrix(axis)
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def resolve_urdf(reference: str, spec_dir: Path) -> Path:
    """``erd:<path>`` is a file of the example-robot-data package; else a path relative to the spec."""
    if reference.startswith("erd:"):
        try:
            dist = importlib.metadata.distribution("example-robot-data")
        except importlib.metadata.PackageNotFoundError:
            raise SmapError("the package example-robot-data is not installed (pip install example-robot-data)") from None
        path = Path(str(dist.locate_file(f"cmeel.prefix/share/example-robot-data/robots/{reference[4:]}")))
    else:
        path = Path(reference)
        if not path.is_absolute():
            path = spec_dir / path
    if not path.is_file():
        raise SmapError(f"URDF file not found: {path}")
    return path


def _spec_path(name_or_path: str | Path) -> tuple[Path, str]:
    text = str(name_or_path)
    candidate = PRESETS_DIR / f"{text}.toml"
    if "/" not in text and not text.endswith(".toml") and candidate.is_file():
        return candidate, text
    path = Path(text)
    if not path.is_file():
        presets = ", ".join(sorted(p.stem for p in PRESETS_DIR.glob("*.toml")))
        raise SmapError(f"unknown robot {text!r}: not a preset ({presets}) nor a spec file")
    return path, text


class InertiaWarning(UserWarning):
    """A URDF link's principal moments break the triangle inequality (physically impossible, but usable)."""


class UnknownKeyWarning(UserWarning):
    """A spec or scenario key that smap does not read (a typo?); it is ignored."""


SPEC_KEYS = {
    "": {"robot", "base", "arm"},
    "robot": {"name", "description"},
    "base": {"mass", "inertia", "scale", "mount_xyz", "mount_rpy", "motion", "size"},
    "arm": {"urdf", "root_link", "end_effector", "free_joints", "locked", "point_masses", "beyond_joint_limits"},
    "arm.point_masses": {"link", "mass", "xyz"},
}
"""The keys of a robot spec, per table (docs/robot-spec.md)."""


def warn_unknown_keys(table: dict, known: set[str], where: str, what: str) -> None:
    """One ``UnknownKeyWarning`` per key of ``table`` not in ``known``."""
    for key in sorted(set(table) - known):
        name = f"{where}.{key}" if where else key
        warnings.warn(f"{what}: unknown key {name} (ignored; known: {', '.join(sorted(known))})",
                      UnknownKeyWarning, stacklevel=3)


def _get(table: dict, key: str, kind, where: str, default=None):
    if key not in table:
        if default is not None:
            return default
        raise SmapError(f"robot spec: missing key {where}.{key}")
    value = table[key]
    if kind is float:
        return _number(value, f"{where}.{key}")
    if not isinstance(value, kind):
        raise SmapError(f"robot spec: {where}.{key} must be a {kind.__name__}, got {value!r}")
    return value


def _number(value, where: str) -> float:
    """A finite TOML number (``nan``, ``inf``, strings and booleans refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SmapError(f"robot spec: {where} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise SmapError(f"robot spec: {where} must be a finite number, got {value!r}")
    return float(value)


def _principal_moments(inertia: np.ndarray) -> np.ndarray:
    """Eigenvalues of a symmetric 3x3 inertia, ascending."""
    return np.linalg.eigvalsh(0.5 * (inertia + inertia.T))


def _check_inertia(inertia: np.ndarray, what: str) -> None:
    """``SmapError`` unless positive definite with principal moments obeying the triangle inequality."""
    w = _principal_moments(inertia)
    moments = ", ".join(f"{v:.6g}" for v in w)
    if not w[0] > 0:
        raise SmapError(f"robot spec: {what} must be positive definite (principal moments {moments} kg m^2)")
    if w[0] + w[1] < w[2] * (1 - 1e-9):
        raise SmapError(f"robot spec: {what} breaks the triangle inequality: principal moments {moments} kg m^2 "
                        "(the largest may not exceed the sum of the other two)")


DIGEST_DECIMALS = 10
"""Decimals (fixed point, SI units and radians) of the numbers hashed into a robot's digest."""


def description_digest(canonical: dict) -> str:
    """sha256 of a robot description whose numbers are written with ``DIGEST_DECIMALS``
    decimals. The float64 model differs between machines in its last bits (numpy's
    ``sin``/``cos`` and BLAS products are not correctly rounded, and how they round depends
    on the CPU's instruction set: an entry that is 0 on one machine is 1e-17 on another);
    at 1e-10 those differences vanish (a value would have to lie within an ulp of a
    rounding boundary), while any change of the robot a user could make shows."""

    def rounded(x):
        if isinstance(x, float):
            text = format(x, f".{DIGEST_DECIMALS}f")
            return "0" if float(text) == 0.0 else text  # -0.000... and 0.000... alike
        if isinstance(x, list):
            return [rounded(v) for v in x]
        if isinstance(x, dict):
            return {k: rounded(v) for k, v in x.items()}
        return x

    return hashlib.sha256(json.dumps(rounded(canonical), sort_keys=True).encode()).hexdigest()


def _vector(table: dict, key: str, size: int, where: str, default=None) -> np.ndarray:
    value = _get(table, key, list, where, default)
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise SmapError(f"robot spec: {where}.{key} must be a list of {size} numbers") from None
    if arr.shape != (size,) or not np.all(np.isfinite(arr)):
        raise SmapError(f"robot spec: {where}.{key} must be a list of {size} finite numbers, got {value!r}")
    return arr


def _inertia_tensor(values: np.ndarray) -> np.ndarray:
    ixx, iyy, izz, ixy, ixz, iyz = values
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _joint_transform(joint: UrdfJoint, value: float) -> np.ndarray:
    T = joint.T_parent_joint.copy()
    if joint.type in ("revolute", "continuous"):
        T[:3, :3] = T[:3, :3] @ rotation_about(joint.axis, value)
    elif joint.type == "prismatic":
        T[:3, 3] = T[:3, 3] + T[:3, :3] @ (joint.axis * value)
    elif joint.type != "fixed":
        raise SmapError(f"joint {joint.name!r} has unsupported type {joint.type!r}")
    return T


def read_toml(path: Path, what: str, noun: str) -> dict:
    """The TOML table of ``path``; an unreadable, non-UTF-8 or malformed file is one
    ``SmapError`` line naming ``what`` (``"robot spec"``, ``"scenario"``) and the path."""
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise SmapError(f"malformed {what} {path}: not a UTF-8 text file (a TOML {noun} is text)") from None
    except OSError as exc:
        raise SmapError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SmapError(f"malformed {what} {path}: {exc}") from None


def load_spec(name_or_path: str | Path) -> tuple[dict, Path, str]:
    path, source = _spec_path(name_or_path)
    return read_toml(path, "robot spec", "spec"), path, source


def build_model(name_or_path: str | Path) -> ChainModel:
    """Read a spec (preset name or TOML path) and reduce it to a ``ChainModel``."""
    spec, spec_path, source = load_spec(name_or_path)
    for section in ("base", "arm"):
        if not isinstance(spec.get(section), dict):
            raise SmapError(f"robot spec {spec_path}: missing section [{section}]")
    base, arm = spec["base"], spec["arm"]
    head = spec.get("robot", {})
    if not isinstance(head, dict):
        raise SmapError(f"robot spec {spec_path}: [robot] must be a table")
    what = f"robot spec {spec_path.name}"
    for where, table in (("", spec), ("robot", head), ("base", base), ("arm", arm)):
        warn_unknown_keys(table, SPEC_KEYS[where], where, what)
    name = str(head.get("name", spec_path.stem))

    scale = _get(base, "scale", float, "base", 1.0)
    if not scale > 0:
        raise SmapError(f"robot spec: base.scale must be positive, got {scale:g}")
    base_mass = _get(base, "mass", float, "base") * scale
    if not base_mass > 0:
        raise SmapError(f"robot spec: base.mass must be positive (kg), got {base_mass / scale:g}")
    base_inertia = _inertia_tensor(_vector(base, "inertia", 6, "base")) * scale
    _check_inertia(base_inertia, "base.inertia")
    T_S_root = transform(_vector(base, "mount_xyz", 3, "base"), _vector(base, "mount_rpy", 3, "base", [0.0, 0.0, 0.0]))
    motion = _get(base, "motion", str, "base", "spatial")
    if motion not in ("spatial", "planar-xz"):
        raise SmapError(f"robot spec: base.motion must be 'spatial' or 'planar-xz', got {motion!r}")
    base_size = _vector(base, "size", 3, "base", [1.0, 1.0, 1.0])
    if np.any(base_size <= 0):
        raise SmapError(f"robot spec: base.size must be three positive lengths (m), got {base_size.tolist()}")

    beyond_joint_limits = arm.get("beyond_joint_limits", False)
    if not isinstance(beyond_joint_limits, bool):
        raise SmapError(f"robot spec: arm.beyond_joint_limits must be true or false, got {beyond_joint_limits!r}")
    urdf_path = resolve_urdf(_get(arm, "urdf", str, "arm"), spec_path.parent)
    urdf = read_urdf(urdf_path)
    root_link = _get(arm, "root_link", str, "arm")
    end_effector = _get(arm, "end_effector", str, "arm")
    for link in (root_link, end_effector):
        if link not in urdf.links:
            raise SmapError(f"robot spec: unknown link {link!r} (not in {urdf_path.name})")
    free = list(_get(arm, "free_joints", list, "arm"))
    if not free:
        raise SmapError("robot spec: arm.free_joints must name at least one joint")
    locked = {str(k): _number(v, f"arm.locked.{k}") for k, v in _get(arm, "locked", dict, "arm", {}).items()}
    for joint in free + list(locked):
        if not isinstance(joint, str) or joint not in urdf.joints:
            raise SmapError(f"robot spec: unknown joint {joint!r} (not in {urdf_path.name})")
    if len(set(free)) != len(free) or set(free) & set(locked):
        twice = next(j for j in free if free.count(j) > 1 or j in locked)
        raise SmapError(f"robot spec: joint {twice!r} is listed twice among free and locked joints")
    for joint, value in locked.items():
        j = urdf.joints[joint]
        if j.type in ("revolute", "prismatic") and not j.lower <= value <= j.upper:
            raise SmapError(f"robot spec: arm.locked.{joint} = {value:g} is outside the joint's limits "
                            f"[{j.lower:g}, {j.upper:g}] in {urdf_path.name}")

    path = urdf.path_between(root_link, end_effector)
    path_names = [j.name for j in path]
    for joint in free:
        if joint not in path_names:
            raise SmapError(f"robot spec: free joint {joint!r} is not on the chain {root_link} -> {end_effector}")
        if urdf.joints[joint].type not in ("revolute", "continuous"):
            raise SmapError(f"robot spec: free joint {joint!r} must be revolute, it is {urdf.joints[joint].type}")
        j = urdf.joints[joint]
        if not (np.isfinite(j.lower) and np.isfinite(j.upper) and j.lower < j.upper):
            raise SmapError(f"robot spec: free joint {joint!r} needs finite limits lower < upper in {urdf_path.name}, "
                            f"got [{j.lower:g}, {j.upper:g}]")
    if [j for j in path_names if j in free] != free:
        raise SmapError("robot spec: arm.free_joints must be listed in chain order from the root link")
    below_root = _subtree_links(urdf, root_link)
    for joint in urdf.joints.values():
        if joint.parent in below_root and joint.type != "fixed" and joint.name not in free and joint.name not in locked:
            raise SmapError(f"robot spec: joint {joint.name!r} is neither free nor locked")

    # Owner body of every link below the root, and the link's pose in its owner's frame.
    owner: dict[str, int] = {root_link: 0}
    T_owner_link: dict[str, np.ndarray] = {root_link: T_S_root}
    order = [root_link]
    for link in order:
        for joint in urdf.joints.values():
            if joint.parent != link:
                continue
            if joint.name in free:
                owner[joint.child] = free.index(joint.name) + 1
                T_owner_link[joint.child] = np.eye(4)
            else:
                owner[joint.child] = owner[link]
                T_owner_link[joint.child] = T_owner_link[link] @ _joint_transform(joint, locked.get(joint.name, 0.0))
            order.append(joint.child)

    n = len(free)
    masses = np.zeros(n + 1)
    parts: list[list[tuple[float, np.ndarray, np.ndarray]]] = [[] for _ in range(n + 1)]
    parts[0].append((base_mass, np.zeros(3), base_inertia))
    for link in order:
        inertial = urdf.links[link]
        if inertial is None or inertial.mass == 0:
            continue
        _check_link_inertia(inertial.inertia, link, urdf_path.name)
        T = T_owner_link[link] @ inertial.T_link_com
        parts[owner[link]].append((inertial.mass, T[:3, 3], T[:3, :3] @ inertial.inertia @ T[:3, :3].T))
    for item in _get(arm, "point_masses", list, "arm", []):
        if not isinstance(item, dict):
            raise SmapError(f"robot spec: arm.point_masses must be tables [[arm.point_masses]] with link, mass, xyz; got {item!r}")
        warn_unknown_keys(item, SPEC_KEYS["arm.point_masses"], "arm.point_masses", what)
        link = _get(item, "link", str, "arm.point_masses")
        if link not in owner:
            raise SmapError(f"robot spec: point mass on unknown link {link!r}")
        where = f"arm.point_masses (link {link!r})"
        mass = _get(item, "mass", float, where)
        if mass < 0:
            raise SmapError(f"robot spec: {where}.mass must be >= 0 (kg), got {mass:g}")
        xyz = _vector(item, "xyz", 3, where, [0.0, 0.0, 0.0])
        parts[owner[link]].append((mass, T_owner_link[link][:3, :3] @ xyz + T_owner_link[link][:3, 3], np.zeros((3, 3))))
    coms, inertias = np.zeros((n + 1, 3)), np.zeros((n + 1, 3, 3))
    for k, body in enumerate(parts):
        m = sum(p[0] for p in body)
        if m <= 0:
            raise SmapError(f"robot spec: the body moved by joint {free[k - 1]!r} has no mass")
        c = sum(p[0] * p[1] for p in body) / m
        inertia = np.zeros((3, 3))
        for mi, ci, Ii in body:
            d = ci - c
            inertia += Ii + mi * (d @ d * np.eye(3) - np.outer(d, d))
        masses[k], coms[k], inertias[k] = m, c, inertia

    # Fixed transforms between consecutive free joints, and the end-effector offset.
    Ts_prev_joint, axes = np.zeros((n, 4, 4)), np.zeros((n, 3))
    T_prev = T_S_root
    k = 0
    for joint in path:
        if joint.name in free:
            Ts_prev_joint[k] = T_prev @ joint.T_parent_joint
            axes[k] = joint.axis
            T_prev = np.eye(4)
            k += 1
        else:
            T_prev = T_prev @ _joint_transform(joint, locked.get(joint.name, 0.0))
    T_last_ee = T_prev

    lower = np.array([urdf.joints[j].lower for j in free])
    upper = np.array([urdf.joints[j].upper for j in free])
    canonical = {
        "name": name,
        "motion": motion,
        "joint_names": free,
        "locked": locked,
        "lower": lower.tolist(),
        "upper": upper.tolist(),
        "masses": masses.tolist(),
        "coms": coms.tolist(),
        "inertias": inertias.tolist(),
        "Ts_prev_joint": Ts_prev_joint.tolist(),
        "axes": axes.tolist(),
        "T_last_ee": T_last_ee.tolist(),
    }
    digest = description_digest(canonical)
    exact_digest = hashlib.sha256(json.dumps(canonical, sort_keys=True).encode()).hexdigest()
    return ChainModel(
        name=name,
        source=source,
        urdf_path=urdf_path,
        joint_names=tuple(free),
        lower=lower,
        upper=upper,
        motion=motion,
        masses=masses,
        coms=coms,
        inertias=inertias,
        Ts_prev_joint=Ts_prev_joint,
        axes=axes,
        T_last_ee=T_last_ee,
        locked=locked,
        T_S_root=T_S_root,
        root_link=root_link,
        end_effector=end_effector,
        base_size=base_size,
        digest=digest,
        exact_digest=exact_digest,
        spec=spec,
        beyond_joint_limits=beyond_joint_limits,
    )


def _check_link_inertia(inertia: np.ndarray, link: str, urdf_name: str) -> None:
    """A URDF link with mass: ``SmapError`` for a non-positive-semidefinite inertia; a warning
    (``InertiaWarning``) when its principal moments break the triangle inequality, which many
    published URDFs do by a little and which the dynamics tolerates."""
    w = _principal_moments(inertia)
    scale = max(float(np.max(np.abs(w))), 1e-300)
    moments = ", ".join(f"{v:.6g}" for v in w)
    if w[0] < -1e-9 * scale:
        raise SmapError(f"robot spec: link {link!r} in {urdf_name} has an inertia that is not positive "
                        f"semi-definite (principal moments {moments} kg m^2)")
    if w[0] + w[1] < w[2] * (1 - 1e-9) - 1e-12 * scale:
        warnings.warn(f"link {link!r} in {urdf_name}: principal moments {moments} kg m^2 break the triangle "
                      "inequality (used as given)", InertiaWarning, stacklevel=4)


def _subtree_links(urdf: UrdfRobot, root: str) -> set[str]:
    links, frontier = {root}, [root]
    while frontier:
        link = frontier.pop()
        for joint in urdf.joints.values():
            if joint.parent == link and joint.child not in links:
                links.add(joint.child)
                frontier.append(joint.child)
    return links
