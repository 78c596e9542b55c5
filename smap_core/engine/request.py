"""What a map computation computes, as a value: ``MapRequest`` (and its ``PruneOptions``).

A request is the description of a map, as pinocchio's ``Model`` is the description of a
robot: a frozen value, compared, hashed, written as JSON (``to_dict`` / ``from_dict``) and
read back. ``MapRequest.prepare()`` turns it into what a run uses, as ``Model.createData()``
does: the robot loaded, every default that depends on the robot resolved, the worker-side
``SearchProblem`` and the map's ``MapFrame``. Where the computation runs is not part of it
(``smap_core.engine.backend.Backend``): the map does not depend on it.

Every default of a computation is a field default here (the scenario files give the search
box, the precision and the initial split; ``from_scenario`` applies overrides to them).
``docs/conventions.md`` lists the fields; a test keeps the list and the dataclass equal.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from smap_core.errors import SmapError

if TYPE_CHECKING:  # pragma: no cover
    from smap_core.engine.search import SearchProblem
    from smap_core.robot.robot import Robot

BATCH_SIZE = 2048
"""Boxes per criterion call. The map does not depend on it (tested with 1024 and 2048)."""
UNIT_BUDGET = 32768
"""Boxes a work unit evaluates before it splits its open frontier into new units: a few
seconds of one core (spatial6-full: ~12,000 boxes per second), so progress and checkpoints
come often and 2 or 200 workers share the load. Smaller units mean smaller batches and a
fixed cost per criterion call that weighs more: planar3 took about 10 % more CPU at 8,192."""
MAX_TASK_SIZE = 64
TASKS_TARGET = 16
"""Default task size: ``2^N / 16`` initial boxes, at most 64 (planar3: 16 tasks of 16,
spatial6: 16 of 64, spatial6-fine: 1024 tasks of 64, fine enough for checkpoints and load
balance). Measured: planar3 with 64 tasks of 4 took 19.2 s, with 16 of 16 15.8 s (each
criterion call costs ~20 ms however small its batch); 64 initial boxes per task run as
fast as 256."""


def default_task_size(initial_splits: int) -> int:
    """Initial boxes per task when the request leaves it open: ``2^N / TASKS_TARGET``, in [1, MAX_TASK_SIZE]."""
    return max(1, min(MAX_TASK_SIZE, 2 ** int(initial_splits) // TASKS_TARGET))


@dataclass(frozen=True)
class PruneOptions:
    """Heuristic pruning (paper III-D): the cloud's parameters and the volume threshold."""

    starts: int = 100_000
    """Random configurations drawn for the near-singular point cloud."""
    keep: float = 0.1
    """Fraction of the starts with the lowest ``|det J*|`` that is descended."""
    iterations: int = 25
    """Descent steps per kept start."""
    levels: int = 2
    """Boxes at most ``levels`` bisections above the finest level may be pruned (measured on
    16 sheet tasks of spatial6: 1.45x fewer evaluations for 1.4x the map volume)."""
    volume: float | None = None
    """Explicit volume threshold (searched coordinates, rad^d); overrides ``levels``."""
    seed: int = 0
    """Seed of the random starts."""

    def __post_init__(self) -> None:
        if self.levels < 0:
            raise SmapError(f"prune levels must be >= 0, got {self.levels}")
        if self.volume is not None and not (np.isfinite(self.volume) and self.volume > 0):
            raise SmapError(f"prune volume must be a positive number, got {self.volume}")
        from smap_core.engine.pruning import CloudOptions

        CloudOptions(starts=self.starts, keep=self.keep, iterations=self.iterations, seed=self.seed)  # validates


def _box(value: Any, what: str) -> tuple[float, ...] | None:
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise SmapError(f"{what} must be numbers, got {value!r}") from None
    return tuple(float(x) for x in arr)


@dataclass(frozen=True)
class MapRequest:
    """A map computation: robot, search box, precision, split, criterion and search options.

    Build one from a scenario, ``MapRequest.from_scenario("spatial6", epsilon=0.02)``, or
    from its fields, ``MapRequest(robot="planar3", epsilon=0.05, initial_splits=4)``; change
    one with ``request.replace(criterion="pa2")``. ``None`` fields are resolved from the
    robot by ``prepare()`` (the ``resolved`` request of its result has none left).
    """

    robot: str
    """Robot preset name or spec file."""
    epsilon: float
    """Precision, rad: a box whose widest searched side is at most this is not bisected."""
    initial_splits: int
    """N: the search box is first bisected into ``2^N`` initial boxes (0 to 24)."""
    lower: tuple[float, ...] | None = None
    """Search box lower corner, one value per free joint (rad). Shape: (n,). None: the joint limits."""
    upper: tuple[float, ...] | None = None
    """Search box upper corner. Shape: (n,). None: the joint limits."""
    search_last: bool = False
    """Search the last free joint too; by default it is held (singularities do not depend on
    it, paper II-B) and the map stores its whole range."""
    criterion: str | None = None
    """Regularity criterion (``certificates.CRITERIA``). None: ``pc2`` for a square ``J*``,
    ``pr2`` for a redundant arm."""
    prepass: bool = True
    """The float sign-change pre-pass (and with it the proofs of singular boxes, status 2)."""
    prune: PruneOptions | None = None
    """Heuristic pruning (paper III-D); None: a pure search. ``True`` means ``PruneOptions()``."""
    task_size: int | None = None
    """Initial boxes per task (fixed by the request, never by the workers). None: ``default_task_size``."""
    unit_budget: int = UNIT_BUDGET
    """Boxes a work unit evaluates before its open frontier becomes new units; the map does not depend on it."""
    attempt_width: float = math.inf
    """The criterion is tried only on boxes whose widest searched side is at most this (rad);
    wider ones are bisected untried. At least ``epsilon``; a scenario may set it."""
    batch_size: int = BATCH_SIZE
    """Boxes per criterion call; the map does not depend on it."""
    scenario: str = ""
    """The scenario (name or file) the request was built from; recorded in the map."""

    def __post_init__(self) -> None:
        from smap_core.engine.criterion_names import NAMES  # the names without the kernels (start-up time)

        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 - frozen
        set_("lower", _box(self.lower, "lower"))
        set_("upper", _box(self.upper, "upper"))
        if self.prune is True:
            set_("prune", PruneOptions())
        elif self.prune is False:
            set_("prune", None)
        elif self.prune is not None and not isinstance(self.prune, PruneOptions):
            raise SmapError(f"prune must be PruneOptions, True or None, got {self.prune!r}")
        if not isinstance(self.robot, str) or not self.robot:
            raise SmapError("give a scenario or a robot (with --lower/--upper/--epsilon/--splits)")
        try:
            set_("epsilon", float(self.epsilon))
            set_("attempt_width", float(self.attempt_width))
        except (TypeError, ValueError):
            raise SmapError(f"epsilon and attempt width must be numbers of radians, got {self.epsilon!r}, {self.attempt_width!r}") from None
        if not (math.isfinite(self.epsilon) and self.epsilon > 0):
            raise SmapError(f"epsilon must be a positive number of radians, got {self.epsilon!r}")
        if not (self.attempt_width >= self.epsilon):
            raise SmapError(f"attempt width must be at least epsilon ({self.epsilon:g} rad), got {self.attempt_width!r}")
        for name, low in (("initial_splits", 0), ("unit_budget", 1), ("batch_size", 1), ("task_size", 1)):
            value = getattr(self, name)
            if value is None and name == "task_size":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise SmapError(f"{name.replace('_', ' ')} must be an integer, got {value!r}")
            set_(name, int(value))
        if not 0 <= self.initial_splits <= 24:
            raise SmapError(f"initial splits N must be in [0, 24], got {self.initial_splits}")
        if self.unit_budget < 1:
            raise SmapError(f"unit budget must be at least 1 box, got {self.unit_budget}")
        if self.batch_size < 1:
            raise SmapError(f"batch size must be at least 1 box, got {self.batch_size}")
        if self.task_size is not None and self.task_size < 1:
            raise SmapError(f"task size must be at least 1 initial box, got {self.task_size}")
        if self.criterion is not None and self.criterion not in NAMES:
            raise SmapError(f"unknown criterion {self.criterion!r}: choose one of {', '.join(NAMES)}")
        set_("search_last", bool(self.search_last))
        set_("prepass", bool(self.prepass))
        set_("scenario", str(self.scenario or ""))

    # --- building -----------------------------------------------------------------------
    @classmethod
    def from_scenario(cls, scenario: str, **overrides: Any) -> MapRequest:
        """The request of a scenario (name, e.g. ``spatial6``, or TOML file), with ``overrides``
        (any field; a ``None`` override keeps the scenario's value)."""
        from smap_core.engine.scenario import load_scenario

        unknown = set(overrides) - {f.name for f in fields(cls)}
        if unknown:
            raise TypeError(f"MapRequest has no field {sorted(unknown)[0]!r}")
        sc = load_scenario(scenario)
        base = dict(robot=sc.robot, lower=sc.lower, upper=sc.upper, epsilon=sc.epsilon, initial_splits=sc.initial_splits,
                    search_last=sc.search_last, attempt_width=sc.attempt_width, criterion=sc.criterion,
                    scenario=str(scenario))
        base.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**base)

    def replace(self, **changes: Any) -> MapRequest:
        """A copy with ``changes`` (validated again)."""
        return replace(self, **changes)

    # --- JSON ---------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The request as JSON-able data (``attempt_width`` infinity as None); ``from_dict`` reads it."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["lower"] = None if self.lower is None else list(self.lower)
        d["upper"] = None if self.upper is None else list(self.upper)
        d["attempt_width"] = self.attempt_width if math.isfinite(self.attempt_width) else None
        d["prune"] = None if self.prune is None else asdict(self.prune)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MapRequest:
        """The request ``to_dict`` wrote; ``SmapError`` on unknown or missing fields."""
        if not isinstance(data, dict):
            raise SmapError(f"a map request must be a table of fields, got {type(data).__name__}")
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise SmapError(f"unknown map request field {sorted(unknown)[0]!r}")
        d = dict(data)
        if d.get("attempt_width", 0.0) is None:
            d["attempt_width"] = math.inf
        if isinstance(d.get("prune"), dict):
            try:
                d["prune"] = PruneOptions(**d["prune"])
            except TypeError as exc:
                raise SmapError(f"bad prune options in a map request: {exc}") from None
        try:
            return cls(**d)
        except TypeError as exc:
            raise SmapError(f"incomplete map request: {exc}".splitlines()[0]) from None

    # --- resolving ----------------------------------------------------------------------
    def prepare(self) -> PreparedRequest:
        """Load the robot, resolve the defaults, check the box: what a run uses (``SmapError`` on bad input)."""
        from smap_core.engine.certificates import check_criterion, default_criterion
        from smap_core.engine.scenario import check_box
        from smap_core.engine.search import SearchProblem
        from smap_core.robot.robot import load_robot

        rob = load_robot(self.robot)
        n = rob.n
        criterion = self.criterion or default_criterion(rob.singularity)
        check_criterion(criterion, n, rob.task_dim, rob.name)
        lower = rob.lower.copy() if self.lower is None else rob.check_q(self.lower, "lower")
        upper = rob.upper.copy() if self.upper is None else rob.check_q(self.upper, "upper")
        if lower.shape != (n,) or upper.shape != (n,):
            raise SmapError(f"lower and upper must have {n} values, one per free joint")
        check_box(rob, lower, upper, "search box")
        if self.prune is not None and rob.singularity == "rank":
            raise SmapError(f"heuristic pruning descends |det J*|, which a redundant arm's {rob.task_dim}x{n} J* does not have: run without --prune")
        eval_lo, eval_hi = lower.astype(float).copy(), upper.astype(float).copy()
        map_lo, map_hi = eval_lo.copy(), eval_hi.copy()
        searched = eval_hi > eval_lo
        if not self.search_last:
            # Singularities do not depend on the last joint (paper II-B): hold it, store its range.
            hold = 0.5 * (eval_lo[-1] + eval_hi[-1])
            eval_lo[-1] = eval_hi[-1] = hold
            map_lo[-1], map_hi[-1] = rob.lower[-1], rob.upper[-1]
            searched[-1] = False
        if not np.any(searched):
            raise SmapError("nothing to search: every coordinate is held (lower == upper)")
        task_size = default_task_size(self.initial_splits) if self.task_size is None else self.task_size
        resolved = replace(self, lower=lower, upper=upper, criterion=criterion, task_size=task_size)
        problem = SearchProblem(
            robot=self.robot, lower=eval_lo, upper=eval_hi, searched=searched, epsilon=self.epsilon,
            initial_splits=self.initial_splits, criterion=criterion, batch_size=self.batch_size, task_size=task_size,
            prepass=self.prepass, unit_budget=self.unit_budget, attempt_width=self.attempt_width,
        )
        frame = MapFrame(robot=rob, search_lower=map_lo, search_upper=map_hi, searched=searched.copy(), search_last=self.search_last)
        return PreparedRequest(request=resolved, problem=problem, frame=frame)


@dataclass(frozen=True)
class MapFrame:
    """Where a map's boxes lie: the robot and the search box as the map stores it (an
    unsearched last joint spans its joint range there, while the ``SearchProblem`` holds it)."""

    robot: Robot
    search_lower: np.ndarray
    """Shape: (n,)."""
    search_upper: np.ndarray
    """Shape: (n,)."""
    searched: np.ndarray
    """Coordinates the search bisects. Shape: (n,) bool."""
    search_last: bool


@dataclass(frozen=True)
class PreparedRequest:
    """A request made ready to run (``MapRequest.prepare``): the request with its defaults
    resolved, the workers' ``SearchProblem`` and the map's ``MapFrame``."""

    request: MapRequest
    """The request, resolved: box, criterion and task size filled in."""
    problem: SearchProblem
    frame: MapFrame

    def identity(self) -> dict:
        """What makes two runs the same computation (JSON-able), checked when a checkpoint is resumed."""
        return identity(self.problem, self.frame, self.request.scenario or None, self.request.prune)


def identity(problem: SearchProblem, frame: MapFrame, scenario: str | None, prune: PruneOptions | None) -> dict:
    """What makes two runs the same computation (JSON-able): checked on resume
    (``PreparedRequest.identity`` passes the prepared request's parts)."""
    from smap_core._version import __version__

    robot = frame["robot"] if isinstance(frame, dict) else frame.robot  # a dict: the frame of build_problem
    return {
        "scenario": str(scenario or ""),
        "robot": str(problem.robot),
        "robot_digest": robot.digest,
        "software_version": __version__,
        "lower": [float(x) for x in problem.lower],
        "upper": [float(x) for x in problem.upper],
        "searched": [bool(x) for x in problem.searched],
        "epsilon": float(problem.epsilon),
        "initial_splits": int(problem.initial_splits),
        "criterion": problem.criterion,
        "batch_size": int(problem.batch_size),
        "task_size": int(problem.task_size),
        "prepass": bool(problem.prepass),
        "unit_budget": int(problem.unit_budget),
        "attempt_width": float(problem.attempt_width) if np.isfinite(problem.attempt_width) else None,
        "prune": None if prune is None else asdict(prune),
        "engine_digest": engine_digest(),
    }


def engine_digest() -> str:
    """SHA-256 of the sources that decide the map: ``smap_core/engine``, ``robot`` and ``arith``."""
    import hashlib

    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for sub in ("arith", "robot", "engine"):
        for f in sorted((root / sub).rglob("*.py")):
            h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()
