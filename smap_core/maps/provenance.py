"""What a map records about its making: the ``Provenance`` value.

A map's boxes say *where* the singular configurations may be; its provenance says what
they were computed for and how: the robot (by name, digest and content), the singular set
enclosed, the search's criterion, epsilon and initial split, the pruning point cloud, when
and by which smap, the scenario, the engine's digest, the request's options, the run's
seconds and workers, and the engine's other statistics.  ``SMap`` holds one ``Provenance``
(``SMap.provenance``); ``subset`` and the merges pass it on unchanged.

The old keyword spelling ``SMap(..., robot=..., criterion=..., stats=...)`` still builds
the same value (``Provenance.from_keywords``); the statistics ``seconds``, ``workers``
and ``scenario`` given inside ``stats`` become fields of their own.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from smap_core.errors import SmapError

SINGULARITY = {"det": "det J* = 0", "rank": "rank J* < 6"}
"""The singularity notions a map may enclose (the file's ``singularity`` field; maps
written before it existed enclose ``det J* = 0``): ``"det"`` for a square J*, ``"rank"``
for a redundant arm's 6x7 J* (rank J* < task dimension)."""

KEYWORDS = ("robot", "robot_digest", "robot_spec", "singularity", "criterion", "epsilon", "initial_splits",
            "created", "software_version", "stats", "cloud")
"""The provenance keywords that ``SMap`` accepted before ``Provenance`` existed."""

_STAT_FIELDS = {"seconds": float, "workers": int, "scenario": str}
"""Statistics that are fields of ``Provenance`` (given inside ``stats`` by older callers)."""


def software_version() -> str:
    """The version of this smap (``"unknown"`` in a partial install)."""
    try:
        from smap_core._version import __version__

        return str(__version__)
    except Exception:  # pragma: no cover - partial installs
        return "unknown"


def now() -> str:
    """The current UTC time, ISO 8601 to the second (``Provenance.created``)."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


@dataclass(frozen=True, eq=False)
class Provenance:
    """What a map records about its making; frozen (``dataclasses.replace`` for a changed copy).

    It holds arrays (``cloud``, array statistics), so ``==`` is identity; compare two
    provenances by ``to_json()`` and their arrays.

    Every field has a default, so a hand-made map (tests, ``synthetic_map``) needs none;
    ``created`` and ``software_version`` default to now and this smap.
    """

    robot: str = ""
    """Robot preset name or spec path the map was computed for."""
    robot_digest: str = ""
    """sha256 (hex) of the canonical robot description; "" if unknown."""
    robot_spec: Mapping[str, str] | None = None
    """The robot spec by content (``smap_core.maps.robot_spec``), or None."""
    singularity: str = "det"
    """The enclosed singular set: a key of ``SINGULARITY``."""
    criterion: str = ""
    """The regularity criterion of the search (``pc2``, ``pr2``, ...)."""
    epsilon: float = float("nan")
    """Width [rad] below which a box is stored undecided."""
    initial_splits: int = 0
    """log2 of the number of initial boxes."""
    created: str = ""
    """ISO 8601 UTC time of the computation ("" is replaced by now)."""
    software_version: str = ""
    """smap version that computed the map ("" is replaced by this one)."""
    scenario: str = ""
    """Scenario name or file the computation started from; "" if none."""
    engine_digest: str = ""
    """Digest of the engine's sources (as in a checkpoint's identity); "" if not recorded."""
    request: str = ""
    """The computation's options as JSON text (the request, or the command line); "" if not recorded."""
    seconds: float = float("nan")
    """Wall-clock seconds of the computation; NaN if unknown."""
    workers: int = 0
    """Workers the computation ran on; 0 if unknown."""
    stats: Mapping[str, Any] = field(default_factory=dict)
    """The engine's other statistics: scalars (numbers, text) and arrays (``boxes_per_level``)."""
    cloud: np.ndarray | None = None
    """Heuristic point cloud (paper III-D) used by the search, or None. Shape: (P, n)."""

    def __post_init__(self) -> None:
        if self.singularity not in SINGULARITY:
            raise SmapError(f"singularity must be one of {sorted(SINGULARITY)}, got {self.singularity!r}")
        set_ = object.__setattr__  # normalise the types once, here (frozen)
        for name in ("robot", "robot_digest", "criterion", "scenario", "engine_digest", "request"):
            set_(self, name, str(getattr(self, name)))
        set_(self, "epsilon", float(self.epsilon))
        set_(self, "initial_splits", int(self.initial_splits))
        set_(self, "seconds", float(self.seconds))
        set_(self, "workers", int(self.workers))
        set_(self, "created", str(self.created or now()))
        set_(self, "software_version", str(self.software_version or software_version()))
        set_(self, "robot_spec", {str(k): str(v) for k, v in self.robot_spec.items()} if self.robot_spec else None)
        set_(self, "stats", dict(self.stats or {}))
        if self.cloud is not None:
            cloud = np.array(self.cloud, dtype=np.float64)
            if cloud.ndim != 2:
                raise SmapError(f"cloud must have shape (P, n), got {cloud.shape}")
            cloud.setflags(write=False)
            set_(self, "cloud", cloud)

    @classmethod
    def from_keywords(cls, base: Provenance | None = None, **keywords: Any) -> Provenance:
        """The provenance of the old keywords (``KEYWORDS``) applied over ``base``.

        ``stats`` may carry ``seconds``, ``workers`` and ``scenario``: they become fields.
        """
        unknown = sorted(set(keywords) - set(KEYWORDS) - set(f.name for f in dataclasses.fields(cls)))
        if unknown:
            raise TypeError(f"unexpected provenance keyword(s): {', '.join(unknown)}")
        base = base or cls()
        changes = {k: v for k, v in keywords.items() if k != "stats"}
        if "stats" in keywords:
            stats = dict(keywords["stats"] or {})
            for name, kind in _STAT_FIELDS.items():
                if name in stats:
                    value = stats.pop(name)
                    changes.setdefault(name, kind(value.decode() if isinstance(value, bytes) else value))
            changes["stats"] = stats
        if changes.get("created") is None:
            changes.pop("created", None)
        if changes.get("software_version") is None:
            changes.pop("software_version", None)
        return dataclasses.replace(base, **changes)

    def all_stats(self) -> dict[str, Any]:
        """``stats`` with ``seconds``, ``workers`` and ``scenario`` put back (``SMap.stats``)."""
        out = dict(self.stats)
        if np.isfinite(self.seconds):
            out["seconds"] = self.seconds
        if self.workers:
            out["workers"] = self.workers
        if self.scenario:
            out["scenario"] = self.scenario
        return out

    def to_json(self) -> dict[str, Any]:
        """The scalar fields and scalar statistics as a JSON-ready dict (arrays, cloud and spec apart)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if f.name in ("robot_spec", "stats", "cloud"):
                continue
            out[f.name] = getattr(self, f.name)
        out["stats"] = {k: _plain(v) for k, v in self.stats.items() if np.ndim(v) == 0}
        return out


def _plain(value: Any) -> Any:
    """A JSON-ready scalar (numpy scalars to Python; NaN stays NaN: ``json`` writes it)."""
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, (np.generic,)):
        return value.item()
    if isinstance(value, (str, bool, int, float)) or value is None:
        return value
    return str(value)


def provenance_from_json(data: Mapping[str, Any], *, robot_spec: Mapping[str, str] | None, cloud: np.ndarray | None,
                         array_stats: Mapping[str, Any]) -> Provenance:
    """The ``Provenance`` of ``to_json``'s dict plus the parts stored apart; SmapError if malformed."""
    names = {f.name for f in dataclasses.fields(Provenance)} - {"robot_spec", "stats", "cloud"}
    try:
        fields = {k: v for k, v in data.items() if k in names}
        stats = dict(data.get("stats") or {})
        stats.update(array_stats)
        return Provenance(**fields, robot_spec=robot_spec, cloud=cloud, stats=stats)
    except (TypeError, ValueError, AttributeError) as exc:
        raise SmapError(f"malformed provenance ({exc})".splitlines()[0]) from None


def dumps(data: Any) -> str:
    """JSON text of ``data`` (sorted keys), the form provenance is stored in."""
    return json.dumps(data, sort_keys=True, allow_nan=True)
