"""Search scenarios: a robot, a search box, the precision and the initial split, as data.

Scenarios live in ``assets/scenarios/*.toml`` beside the robot presets. Bounds may be
numbers or short expressions in ``pi`` (``"-2*pi/15"``). A joint given a single value is
held at it (``lower == upper``). Unless ``search_last`` is true, the last free joint is
not searched: singularities do not depend on it (paper, Section II-B), so the map holds
for every value of it and stores its full joint range.
"""

from __future__ import annotations

import ast
import math
import operator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smap_core.engine.criterion_names import NAMES
from smap_core.errors import SmapError
from smap_core.robot.model import ASSETS, read_toml, warn_unknown_keys

SCENARIOS_DIR = ASSETS / "scenarios"

_OPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv, ast.Pow: operator.pow}


def parse_angle(value: object, what: str) -> float:
    """A number or an arithmetic expression in ``pi`` (``"-pi/2"``, ``"2*pi/15"``)."""
    if isinstance(value, bool):
        raise SmapError(f"{what}: expected a number, got {value!r}")
    if isinstance(value, (int, float)):
        result = float(value)
    elif isinstance(value, str):

        def ev(node: ast.AST) -> float:
            if isinstance(node, ast.Expression):
                return ev(node.body)
            if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
                return float(node.value)
            if isinstance(node, ast.Name) and node.id == "pi":
                return math.pi
            if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
                return -ev(node.operand) if isinstance(node.op, ast.USub) else ev(node.operand)
            if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
                return _OPS[type(node.op)](ev(node.left), ev(node.right))
            raise ValueError

        try:
            result = ev(ast.parse(value.strip(), mode="eval"))
        except (SyntaxError, ValueError, ZeroDivisionError):
            raise SmapError(f"{what}: cannot read {value!r} as an angle (a number or an expression in pi)") from None
    else:
        raise SmapError(f"{what}: expected a number, got {value!r}")
    if not math.isfinite(result):
        raise SmapError(f"{what}: {value!r} is not finite")
    return result


@dataclass(frozen=True)
class Scenario:
    """What to search: robot, box, precision, initial split."""

    name: str
    robot: str
    lower: np.ndarray
    """Search box lower bounds in map-coordinate (free-joint) order. Shape: (n,)."""
    upper: np.ndarray
    epsilon: float
    initial_splits: int
    search_last: bool
    attempt_width: float = float("inf")
    """Widest box the criterion is tried on (``SearchProblem.attempt_width``); default: all."""
    criterion: str | None = None
    """The scenario's criterion (``certificates.CRITERIA``); None: the robot's default."""


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A scenario by name (``planar3``, ``spatial6``, ...) or TOML path."""
    text = str(name_or_path)
    path = SCENARIOS_DIR / f"{text}.toml"
    if "/" in text or text.endswith(".toml") or not path.is_file():
        path = Path(text)
        if not path.is_file():
            known = ", ".join(sorted(p.stem for p in SCENARIOS_DIR.glob("*.toml")))
            raise SmapError(f"unknown scenario {text!r}: not one of {known} nor a scenario file")
    data = read_toml(path, "scenario", "scenario")
    head, search = data.get("scenario"), data.get("search")
    if not isinstance(head, dict) or not isinstance(search, dict):
        raise SmapError(f"malformed scenario {path}: needs [scenario] and [search] sections")
    from smap_core.robot.robot import load_robot

    robot_ref = str(head.get("robot", ""))
    if robot_ref.endswith(".toml") and not Path(robot_ref).is_absolute():
        robot_ref = str((path.parent / robot_ref).resolve())  # a spec beside the scenario
    what = f"scenario {path.name}"
    warn_unknown_keys(data, {"scenario", "search", "planner"}, "", what)
    warn_unknown_keys(head, {"name", "description", "robot", "epsilon", "initial_splits", "search_last", "attempt_width", "criterion"}, "scenario", what)
    if not robot_ref:
        raise SmapError(f"{what}: [scenario] needs robot = a preset name or a spec file")
    robot = load_robot(robot_ref)
    lower, upper = box_from_table(robot, search, what)
    epsilon = parse_angle(head.get("epsilon"), f"{what}: epsilon")
    if not epsilon > 0:
        raise SmapError(f"{what}: epsilon must be positive (rad), got {epsilon:g}")
    attempt = parse_angle(head["attempt_width"], f"{what}: attempt_width") if "attempt_width" in head else float("inf")
    if not attempt >= epsilon:
        raise SmapError(f"{what}: attempt_width must be at least epsilon ({epsilon:g} rad), got {attempt:g}")
    criterion = head.get("criterion")
    if criterion is not None:
        if criterion not in NAMES:
            raise SmapError(f"{what}: unknown criterion {criterion!r}: choose one of {', '.join(NAMES)}")
    splits = head.get("initial_splits", 0)
    if isinstance(splits, bool) or not isinstance(splits, int) or not 0 <= splits <= 24:
        raise SmapError(f"{what}: initial_splits must be an integer in [0, 24], got {splits!r}")
    return Scenario(
        name=str(head.get("name", path.stem)),
        robot=robot_ref,
        lower=lower,
        upper=upper,
        epsilon=epsilon,
        initial_splits=splits,
        search_last=_flag(head, "search_last", what),
        attempt_width=attempt,
        criterion=criterion,
    )


def _flag(table: dict, key: str, what: str) -> bool:
    value = table.get(key, False)
    if not isinstance(value, bool):
        raise SmapError(f"{what}: {key} must be true or false, got {value!r}")
    return value


def check_box(robot, lower: np.ndarray, upper: np.ndarray, what: str) -> None:
    """``SmapError`` naming the joint when [lower, upper] is inverted or leaves the URDF joint
    limits (unless the robot spec sets ``arm.beyond_joint_limits``)."""
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    for i, name in enumerate(robot.joint_names):
        if lower[i] > upper[i]:
            raise SmapError(f"{what} inverted at {name}: lower {lower[i]:g} > upper {upper[i]:g}")
    if robot.model.beyond_joint_limits:
        return
    tol = 1e-12 * np.maximum(1.0, np.abs(robot.lower) + np.abs(robot.upper))
    for i, name in enumerate(robot.joint_names):
        if lower[i] < robot.lower[i] - tol[i] or upper[i] > robot.upper[i] + tol[i]:
            raise SmapError(f"{what}: {name} range [{lower[i]:g}, {upper[i]:g}] leaves the joint limits "
                            f"[{robot.lower[i]:g}, {robot.upper[i]:g}] of {robot.urdf_path.name}")


def box_from_table(robot, table: dict, what: str) -> tuple[np.ndarray, np.ndarray]:
    """``{joint: [lo, hi] | value}`` -> (lower, upper) in the robot's joint order.

    Unknown joints, inverted ranges and ranges outside the URDF joint limits (see
    ``check_box``) are refused with a ``SmapError`` naming the joint.
    """
    unknown = set(table) - set(robot.joint_names)
    if unknown:
        raise SmapError(f"{what}: unknown joint {sorted(unknown)[0]!r} (free joints: {', '.join(robot.joint_names)})")
    lower, upper = robot.lower.copy(), robot.upper.copy()
    for i, name in enumerate(robot.joint_names):
        if name not in table:
            continue
        value = table[name]
        if isinstance(value, list):
            if len(value) != 2:
                raise SmapError(f"{what}: {name} needs [lower, upper], got {value!r}")
            lower[i], upper[i] = (parse_angle(v, f"{what}: {name}") for v in value)
        else:
            lower[i] = upper[i] = parse_angle(value, f"{what}: {name}")
    check_box(robot, lower, upper, what)
    return lower, upper
