"""Maps as the explorer holds them: the SMap, its slice index and its provenance.

``MapEntry.open`` loads a map file and checks it against the robot (digest and joint
names), so a foreign map is refused with one line (``SmapError``) before anything is
drawn.  For a large map the distance index (``SMap.index``) is built on a background
thread; slices are served by the ``SliceIndex`` from the first moment, the distance
readout says "indexing" until the index is ready.  ``prepare`` loads the map and the robot
the explorer (and its review command) start with.  No viser here.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.logic.certified import searched_joints
from app.logic.slicing import SliceIndex
from smap_core.robot.robot import load_robot
from smap_core.errors import SmapError
from smap_core.maps.robot_spec import map_robot
from smap_core.maps.measure import singularity_of
from smap_core.maps.smap import SINGULARITY, SMap, load_map
from smap_core.resources import shipped

BACKGROUND_INDEX = 100_000
"""Maps with more boxes than this build their distance index on a background thread (the
whole-robot map's 984k boxes take a few seconds): the explorer serves its first page at once,
the readout certifies with the on-demand proofs meanwhile and says "indexing" for the map's
distances."""

DEFAULT_MAP = "spatial6-full.h5"
"""The map the explorer opens by default: the whole robot's (panda_joint1, 2, 4, 5, 6 over their limits)."""

DATA_DIR = shipped("data")
"""The shipped maps: ``data/`` of the source tree or of the installed package (smap_core.resources)."""


def default_map_path() -> Path:
    """data/spatial6-full.h5 (the whole robot), else data/spatial6.h5, else data/planar3.h5."""
    for name in (DEFAULT_MAP, "spatial6.h5", "planar3.h5"):
        if (DATA_DIR / name).is_file():
            return DATA_DIR / name
    return DATA_DIR / "spatial6.h5"


def check_compatible(smap: Any, robot: Any) -> None:
    """``SmapError`` when ``smap`` was not computed for ``robot`` (digest or joints differ)."""
    if smap.robot_digest and not robot.matches_digest(smap.robot_digest):
        raise SmapError(f"the map was computed for another robot (map digest {smap.robot_digest[:12]}..., "
                        f"robot {robot.source!r} digest {robot.digest[:12]}...); use the map's robot or recompute the map")
    if tuple(smap.joints) != tuple(robot.joint_names):
        raise SmapError(f"the map's joints {list(smap.joints)} differ from the robot's {list(robot.joint_names)}")


@dataclass
class MapEntry:
    """A loaded map, shared read-only by the clients that show it."""

    smap: Any
    index: SliceIndex
    name: str
    path: Path | None = None
    open_seconds: float = 0.0
    """Time to read the file and build the slice index, s."""
    index_seconds: float = float("nan")
    """Time to build the distance index, s (nan until built)."""
    placeholder: bool = False
    """No map: an empty map over the robot's joint limits (``MapEntry.none``) that keeps the
    sliders, the view frame and the slice machinery working; the readout certifies on demand."""
    _ready: threading.Event = field(default_factory=threading.Event)

    @classmethod
    def none(cls, robot: Any) -> MapEntry:
        """No map: an empty ``SMap`` over the joint limits of ``robot`` (searched: the free
        joints but the last, as the on-demand certificates measure)."""
        lo, hi = np.asarray(robot.lower, dtype=np.float64), np.asarray(robot.upper, dtype=np.float64)
        searched = searched_joints(robot)
        n = robot.n
        smap = SMap(np.zeros((0, n)), np.zeros((0, n)), np.zeros(0, dtype=np.uint8), joints=list(robot.joint_names),
                    search_lower=lo, search_upper=hi, searched=searched, robot=str(robot.source),
                    robot_digest=robot.digest, criterion="none", singularity=singularity_of(robot))
        entry = cls.from_smap(smap, "no map", None, background=False)
        entry.placeholder = True
        return entry

    @property
    def cache(self) -> Any:
        """The map to use as the certificates' cache: None without a map or until its index is built."""
        return None if self.placeholder or not self.ready else self.smap

    @classmethod
    def from_smap(cls, smap: Any, name: str, path: Path | None = None, *, t0: float | None = None,
                  background: bool | None = None) -> MapEntry:
        t0 = time.perf_counter() if t0 is None else t0
        entry = cls(smap, SliceIndex.build(smap.lower, smap.upper), name, path)
        entry.open_seconds = time.perf_counter() - t0
        if background is None:
            background = len(smap) > BACKGROUND_INDEX
        if background:
            threading.Thread(target=entry._build_index, name="smap-index", daemon=True).start()
        else:
            entry._build_index()
        return entry

    @classmethod
    def open(cls, path: str | Path, robot: Any, *, background: bool | None = None) -> MapEntry:
        """Load and check a map file; ``SmapError`` (one line) when it is missing, foreign or for another robot."""
        t0 = time.perf_counter()
        path = Path(path).expanduser()
        smap = load_map(path)
        check_compatible(smap, robot)
        return cls.from_smap(smap, path.name, path.resolve(), t0=t0, background=background)

    def _build_index(self) -> None:
        t0 = time.perf_counter()
        try:
            _ = self.smap.index
            if len(self.smap) and not self.placeholder:  # the certificates' k-d tree of the box centres (their cache)
                self.smap.boxes_near(self.smap.lower[0], 0.0)
        finally:
            self.index_seconds = time.perf_counter() - t0
            self._ready.set()

    @property
    def ready(self) -> bool:
        """Whether distance queries are available (the index is built)."""
        return self._ready.is_set()

    def wait_ready(self, timeout: float | None = None) -> bool:
        return self._ready.wait(timeout)

    def describe(self) -> str:
        if self.placeholder:
            return ("**no map**: the readout certifies the clearance on demand (the on-demand proofs over the "
                    "joint limits); open or compute a map below to see one.")
        s = self.smap
        counts = [int((s.status == k).sum()) for k in range(3)]
        where = str(self.path) if self.path else "computed in this session (not saved)"
        return (f"**{self.name}**: {len(s):,} boxes ({counts[2]:,} proven singular, {counts[1]:,} heuristic, "
                f"{counts[0]:,} undecided) enclosing {SINGULARITY[s.singularity]}; robot `{s.robot}`, "
                f"criterion `{s.criterion}`, "
                f"epsilon {s.epsilon:g} rad. File: `{where}`. Opened in {self.open_seconds * 1e3:.0f} ms.")


def load_named_robot(name: str) -> Any:
    """``load_robot(name)`` with one-line ``SmapError``s."""
    try:
        return load_robot(name)
    except SmapError:
        raise
    except (OSError, ValueError) as exc:
        raise SmapError(f"cannot load robot {name!r}: {exc}".splitlines()[0]) from exc


def prepare(map_path: str | None, robot_name: str | None) -> tuple[MapEntry, Any]:
    """Load the map and the robot (``robot_name``, else the map's) and check them; ``SmapError`` with one line on bad input.

    ``map_path`` None: no map (``MapEntry.none``), the robot ``robot_name`` alone."""
    t0 = time.perf_counter()
    if map_path is None:
        if not robot_name:
            raise SmapError("without a map, name the robot (--robot)")
        robot = load_named_robot(robot_name)
        return MapEntry.none(robot), robot
    smap = load_map(map_path)
    name = robot_name or smap.robot
    if not name:
        raise SmapError(f"{map_path!r} does not name its robot; pass --robot")
    if robot_name is None and getattr(smap, "robot_spec", None):  # the map's robot, else its embedded spec
        robot = map_robot(smap)[0]
    else:
        robot = load_named_robot(name)
    check_compatible(smap, robot)
    path = Path(map_path).expanduser().resolve()
    return MapEntry.from_smap(smap, path.name, path, t0=t0), robot
