"""Robot specs, URDFs and scenarios are validated at load: one ``SmapError`` naming the key and the joint or link."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import smap_core
from smap_core import SmapError
from smap_core.engine.compute import build_problem
from smap_core.engine.scenario import SCENARIOS_DIR, load_scenario
from smap_core.robot.model import PRESETS_DIR, InertiaWarning

SPEC = (PRESETS_DIR / "spatial6.toml").read_text()
SCENARIO = (SCENARIOS_DIR / "spatial6-small.toml").read_text()


def _spec(tmp_path, old: str, new: str, name: str = "robot.toml"):
    assert old in SPEC, old
    path = tmp_path / name
    path.write_text(SPEC.replace(old, new, 1))
    return str(path)


@pytest.mark.parametrize(
    "old, new, match",
    [
        ("panda_joint3 = 0.0", 'panda_joint3 = "x"', r"arm\.locked\.panda_joint3 must be a number, got 'x'"),
        ("panda_joint3 = 0.0", "panda_joint3 = nan", r"arm\.locked\.panda_joint3 must be a finite number"),
        ("panda_joint3 = 0.0", "panda_joint3 = 5.0", r"arm\.locked\.panda_joint3 = 5 is outside the joint's limits \[-2.8973, 2.8973\]"),
        ("panda_finger_joint1 = 0.0", "panda_finger_joint1 = -0.01", r"arm\.locked\.panda_finger_joint1 = -0.01 is outside"),
        ("mass = 322.0", "mass = nan", r"base\.mass must be a finite number, got nan"),
        ("mass = 322.0", "mass = inf", r"base\.mass must be a finite number, got inf"),
        ("mass = 322.0", "mass = -322.0", r"base\.mass must be positive"),
        ("mass = 322.0", "mass = 0", r"base\.mass must be positive"),
        ("scale = 1.0", "scale = inf", r"base\.scale must be a finite number"),
        ("scale = 1.0", "scale = -1.0", r"base\.scale must be positive"),
        ("[0.2, 0.0, 0.4775]", "[0.2, inf, 0.4775]", r"base\.mount_xyz must be a list of 3 finite numbers"),
        ("mount_rpy = [0.0, 0.0, 0.0]", "mount_rpy = [0.0, nan, 0.0]", r"base\.mount_rpy must be a list of 3 finite numbers"),
        ("[46.87, 32.11, 40.52, -1.61, -2.58, -1.29]", "[46.87, nan, 40.52, -1.61, -2.58, -1.29]", r"base\.inertia must be a list of 6 finite"),
        ("[46.87, 32.11, 40.52, -1.61, -2.58, -1.29]", "[1.0, 1.0, 5.0, 0, 0, 0]", r"base\.inertia breaks the triangle inequality"),
        ("[46.87, 32.11, 40.52, -1.61, -2.58, -1.29]", "[1.0, 1.0, 1.0, 2.0, 0, 0]", r"base\.inertia must be positive definite"),
        ("[46.87, 32.11, 40.52, -1.61, -2.58, -1.29]", "[1.0, 1.0, 0.0, 0, 0, 0]", r"base\.inertia must be positive definite"),
        ("size = [1.2, 1.0, 0.95]", "size = [1.2, 0.0, 0.95]", r"base\.size must be three positive lengths"),
        ("mass = 3.0", "mass = -3.0", r"arm\.point_masses \(link 'panda_link8'\)\.mass must be >= 0"),
        ("mass = 3.0", "mass = nan", r"arm\.point_masses \(link 'panda_link8'\)\.mass must be a finite number"),
        ("xyz = [0.0, 0.0, 0.0]", "xyz = [0.0, 0.0, inf]", r"arm\.point_masses \(link 'panda_link8'\)\.xyz must be a list of 3 finite"),
        ('"panda_joint6", "panda_joint7"]', '"panda_joint6", "panda_joint7", "panda_joint7"]', r"joint 'panda_joint7' is listed twice"),
        ('motion = "spatial"', 'motion = "planar"', r"base\.motion must be 'spatial' or 'planar-xz'"),
    ],
)
def test_bad_spec_values_are_one_line_naming_the_key(tmp_path, old, new, match):
    path = _spec(tmp_path, old, new)
    with pytest.raises(SmapError, match=match) as info:
        smap_core.load_robot(path)
    assert "\n" not in str(info.value)


def test_a_nan_in_the_spec_never_reaches_the_dynamics(tmp_path):
    """Before: ``mass = nan`` loaded, det J* was NaN and the search raised LinAlgError."""
    for old, new in (("mass = 322.0", "mass = nan"), ("panda_joint3 = 0.0", "panda_joint3 = inf"),
                     ("[0.2, 0.0, 0.4775]", "[nan, 0.0, 0.4775]")):
        with pytest.raises(SmapError):
            smap_core.load_robot(_spec(tmp_path, old, new, f"s{abs(hash(new))}.toml"))


def test_binary_spec_and_scenario_files_are_refused(tmp_path):
    blob = bytes(range(256)) * 4  # not UTF-8
    (tmp_path / "robot.toml").write_bytes(blob)
    with pytest.raises(SmapError, match="not a UTF-8 text file"):
        smap_core.load_robot(str(tmp_path / "robot.toml"))
    (tmp_path / "scenario.toml").write_bytes(blob)
    with pytest.raises(SmapError, match="not a UTF-8 text file"):
        load_scenario(str(tmp_path / "scenario.toml"))


def _urdf(tmp_path, *, inertia="0.01 0.02 0.02", limit='lower="-3" upper="3"') -> str:
    """A one-joint arm; ``inertia`` (principal moments) is link l1's, l0 is a plain link."""
    def link(name: str, moments: str) -> str:
        ixx, iyy, izz = moments.split()
        return (f'<link name="{name}"><inertial><origin xyz="0.1 0 0"/><mass value="1"/>'
                f'<inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial></link>')

    joint = (f'<joint name="j1" type="revolute"><parent link="l0"/><child link="l1"/><origin xyz="0.2 0 0"/>'
             f'<axis xyz="0 0 1"/><limit {limit}/></joint>')
    (tmp_path / "arm.urdf").write_text(f"<robot name='one'>{link('l0', '0.01 0.02 0.02')}{link('l1', inertia)}{joint}</robot>")
    spec = tmp_path / "one.toml"
    spec.write_text('[base]\nmass = 10.0\ninertia = [1, 1, 1, 0, 0, 0]\nmount_xyz = [0.3, 0, 0]\n'
                    '[arm]\nurdf = "arm.urdf"\nroot_link = "l0"\nend_effector = "l1"\nfree_joints = ["j1"]\n')
    return str(spec)


def test_urdf_inertias_and_limits_are_checked_per_link_and_joint(tmp_path):
    assert smap_core.load_robot(_urdf(tmp_path)).n == 1
    cases = [
        (dict(inertia="0.01 -0.02 0.02"), r"link 'l1' in arm.urdf has an inertia that is not positive semi-definite"),
        (dict(limit='lower="x" upper="3"'), r"joint 'j1' has a non-numeric lower limit 'x'"),
        (dict(limit='lower="3" upper="-3"'), r"joint 'j1' has lower limit 3 > upper limit -3"),
        (dict(limit='upper="3"'), r"free joint 'j1' needs finite limits"),
    ]
    for k, (kwargs, match) in enumerate(cases):
        folder = tmp_path / str(k)
        folder.mkdir()
        with pytest.raises(SmapError, match=match):
            smap_core.load_robot(_urdf(folder, **kwargs))


def test_urdf_triangle_violation_is_one_warning_naming_the_link(tmp_path):
    """Many published URDFs break the triangle inequality a little: usable, but said."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot = smap_core.load_robot(_urdf(tmp_path, inertia="0.01 0.01 0.05"))
    assert robot.n == 1
    msgs = [str(w.message) for w in caught if issubclass(w.category, InertiaWarning)]
    assert len(msgs) == 1 and "link 'l1' in arm.urdf" in msgs[0] and "triangle" in msgs[0], msgs


def _scenario(tmp_path, old: str, new: str) -> str:
    assert old in SCENARIO, old
    path = tmp_path / "sc.toml"
    path.write_text(SCENARIO.replace(old, new, 1))
    return str(path)


@pytest.mark.parametrize(
    "old, new, match",
    [
        ('panda_joint4 = ["-2*pi/15", -0.33]', "panda_joint4 = [-0.4, 0.1]",
         r"panda_joint4 range \[-0.4, 0.1\] leaves the joint limits \[-3.0718, -0.0698\] of panda.urdf"),
        ("panda_joint1 = [0.2, 0.4]", "panda_joint1 = [-3.0, 0.4]", r"panda_joint1 range \[-3, 0.4\] leaves the joint limits"),
        ("panda_joint7 = 0.0", "panda_joint7 = 3.0", r"panda_joint7 range \[3, 3\] leaves the joint limits"),
        ("panda_joint1 = [0.2, 0.4]", "panda_joint1 = [0.4, 0.2]", r"inverted at panda_joint1: lower 0.4 > upper 0.2"),
        ("initial_splits = 4", "initial_splits = nan", r"initial_splits must be an integer in \[0, 24\], got nan"),
        ("initial_splits = 4", 'initial_splits = "4"', r"initial_splits must be an integer"),
        ("initial_splits = 4", "initial_splits = 40", r"initial_splits must be an integer in \[0, 24\], got 40"),
        ("search_last = false", 'search_last = "no"', r"search_last must be true or false"),
        ("epsilon = 0.03", "epsilon = 0", r"epsilon must be positive"),
        ("epsilon = 0.03", "epsilon = inf", r"epsilon: inf is not finite"),
    ],
)
def test_bad_scenarios_name_the_joint_or_key(tmp_path, old, new, match):
    with pytest.raises(SmapError, match=match):
        load_scenario(_scenario(tmp_path, old, new))


def test_explicit_region_outside_the_limits_is_refused_by_joint_name():
    lower = np.array([0.0, -1.0, -0.4, 0.0, 0.5, 0.0])
    upper = np.array([0.3, -0.8, 0.2, 0.1, 0.9, 0.0])  # panda_joint4's upper limit is -0.0698
    with pytest.raises(SmapError, match=r"search box: panda_joint4 range \[-0.4, 0.2\] leaves the joint limits"):
        build_problem(robot="spatial6", lower=lower, upper=upper, epsilon=0.1, initial_splits=2)
    upper[2] = -0.3
    problem, _ = build_problem(robot="spatial6", lower=lower, upper=upper, epsilon=0.1, initial_splits=2)
    assert problem.n_initial == 4
    lower[0] = 0.5
    with pytest.raises(SmapError, match=r"inverted at panda_joint1"):
        build_problem(robot="spatial6", lower=lower, upper=upper, epsilon=0.1, initial_splits=2)


def test_a_robot_may_declare_its_limits_advisory():
    """planar3 (the paper's planar robot) searches beyond the Panda's joint 4 and 6 limits, as declared."""
    robot = smap_core.load_robot("planar3")
    assert robot.model.beyond_joint_limits
    sc = load_scenario("planar3")
    assert sc.upper[1] == pytest.approx(math.pi / 2) and sc.upper[1] > robot.upper[1]
    assert not smap_core.load_robot("spatial6").model.beyond_joint_limits


def test_unknown_keys_warn_once_each(tmp_path):
    """A typo is legal TOML but odd: one warning naming the key, and the key is ignored."""
    from smap_core.robot.model import UnknownKeyWarning

    path = _spec(tmp_path, "scale = 1.0", "scael = 2.0")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot = smap_core.load_robot(path)
    msgs = [str(w.message) for w in caught if issubclass(w.category, UnknownKeyWarning)]
    assert len(msgs) == 1 and "unknown key base.scael" in msgs[0], msgs
    assert robot.digest == smap_core.load_robot("spatial6").digest  # scale stayed 1
    sc = _scenario(tmp_path, "epsilon = 0.03", "epsilon = 0.03\nepsilom = 0.1")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        load_scenario(sc)
    assert [str(w.message) for w in caught if "scenario.epsilom" in str(w.message)]
