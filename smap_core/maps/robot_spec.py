"""The robot a map was computed for, embedded in the map: capture at compute time, rebuild later.

A map names its robot (``SMap.robot``: a preset name or a spec path) and its digest
(``SMap.robot_digest``, sha256 of the canonical robot description).  A path can move or
vanish, so the engine also stores the robot's *content* (``SMap.robot_spec``, the file
group ``robot_spec``, docs/map-format.md):

* ``toml``: the spec TOML text; ``source``: the name or path it was loaded by;
  ``spec_path``: the spec file's absolute path at compute time;
* ``urdf_reference``: the spec's ``arm.urdf`` value; ``urdf_path``: the file it resolved
  to; ``urdf_sha256``: sha256 of that file; ``urdf``: its text.

``map_robot(smap, name)`` loads the robot for a map's queries: the given ``name``, else
the map's own robot by name, else (the name is gone, does not load, or now describes
another robot) the embedded spec, rebuilt in a temporary folder with ``arm.urdf``
pointing at the original URDF when it is still there unchanged, or at a copy of the
embedded text.  Whatever is loaded must have the map's digest.
"""

from __future__ import annotations

import hashlib
import json
import re
import tempfile
import tomllib
from pathlib import Path
from typing import Any

from smap_core.errors import SmapError

_MATERIALISED: dict[str, tempfile.TemporaryDirectory] = {}
"""Temporary folders of rebuilt specs, by digest; removed when the process ends."""


def capture_robot_spec(robot: Any) -> dict[str, str] | None:
    """The embeddable description of ``robot`` (a ``Robot``), or None when its files changed since it loaded."""
    from smap_core.robot.model import load_spec

    try:
        spec, spec_path, source = load_spec(robot.source)
        text = Path(spec_path).read_text()
        urdf_path = Path(robot.urdf_path)
        urdf = urdf_path.read_bytes()
    except (OSError, SmapError, UnicodeDecodeError):
        return None
    if tomllib.loads(text) != robot.model.spec:  # the file changed after the robot was loaded
        return None
    try:
        urdf_text = urdf.decode()
    except UnicodeDecodeError:
        return None
    return {
        "toml": text,
        "source": str(source),
        "spec_path": str(Path(spec_path).resolve()),
        "urdf_reference": str(spec.get("arm", {}).get("urdf", "")),
        "urdf_path": str(urdf_path.resolve()),
        "urdf_sha256": hashlib.sha256(urdf).hexdigest(),
        "urdf": urdf_text,
    }


def _retarget(text: str, reference: str, new: str) -> str:
    """The spec text with its ``urdf = <reference>`` value replaced by ``new`` (checked by re-parsing)."""
    for quoted in (json.dumps(reference), f"'{reference}'", f'"{reference}"'):
        pattern = re.compile(r"(^[ \t]*urdf[ \t]*=[ \t]*)" + re.escape(quoted), re.MULTILINE)
        out, count = pattern.subn(lambda m: m.group(1) + json.dumps(new), text, count=1)
        if count:
            try:
                if tomllib.loads(out).get("arm", {}).get("urdf") == new:
                    return out
            except tomllib.TOMLDecodeError:
                pass
    raise SmapError("the map's embedded robot spec cannot be rebuilt (its arm.urdf entry was not found)")


def robot_from_spec(spec: dict[str, str], digest: str = "") -> Any:
    """Rebuild the robot of an embedded spec; ``SmapError`` when it is incomplete or not of ``digest``."""
    from smap_core.robot.robot import load_robot

    for key in ("toml", "urdf", "urdf_sha256", "urdf_reference"):
        if key not in spec:
            raise SmapError(f"the map's embedded robot spec lacks {key!r}")
    if digest and digest in _MATERIALISED:
        folder = Path(_MATERIALISED[digest].name)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="smap-robot-")
        folder = Path(tmp.name)
        urdf_path = Path(spec.get("urdf_path", ""))
        try:
            same = urdf_path.is_file() and hashlib.sha256(urdf_path.read_bytes()).hexdigest() == spec["urdf_sha256"]
        except OSError:
            same = False
        if not same:  # the URDF moved or changed: the embedded copy (meshes may then be missing)
            urdf_path = folder / (Path(spec.get("urdf_path", "arm.urdf")).name or "arm.urdf")
            urdf_path.write_text(spec["urdf"])
        name = Path(spec.get("spec_path", "robot.toml")).name or "robot.toml"
        (folder / name).write_text(_retarget(spec["toml"], spec["urdf_reference"], str(urdf_path)))
        key = digest or hashlib.sha256(spec["toml"].encode()).hexdigest()
        _MATERIALISED[key] = tmp
    toml = next(folder.glob("*.toml"))
    robot = load_robot(str(toml))
    if digest and not robot.matches_digest(digest):
        raise SmapError(f"the map's embedded robot spec builds another robot (digest {robot.digest[:12]}..., "
                        f"map {digest[:12]}...)")
    return robot


def map_robot(smap: Any, name: str | None = None) -> tuple[Any, str]:
    """The robot for a map's det J*: ``(robot, note)`` or ``(None, why)``.

    ``name`` given: that robot, which must have the map's digest (``SmapError`` otherwise,
    or when it does not load).  Else the map's robot by name, falling back to the spec
    embedded in the map when the name is gone, does not load or now has another digest
    (``note`` then says so).  ``(None, why)`` when neither gives the map's robot.
    """
    from smap_core.robot.robot import load_robot

    if name:
        try:
            robot = load_robot(name)
        except SmapError:
            raise
        except Exception as exc:
            raise SmapError(f"cannot load robot {name!r}: {exc}".splitlines()[0]) from exc
        if smap.robot_digest and not robot.matches_digest(smap.robot_digest):
            raise SmapError(f"robot {name!r} (digest {robot.digest[:12]}...) is not the map's robot "
                            f"(digest {smap.robot_digest[:12]}...)")
        return robot, ""
    target = smap.robot
    embedded = getattr(smap, "robot_spec", None)
    why = "the map names no robot"
    if target and target != "synthetic":
        try:
            robot = load_robot(target)
        except Exception as exc:  # a map made elsewhere may name a spec path that is not here
            why = str(exc).splitlines()[0] if isinstance(exc, SmapError) else f"cannot load robot {target!r}"
        else:
            if not smap.robot_digest or robot.matches_digest(smap.robot_digest):
                return robot, ""
            why = (f"robot {target!r} (digest {robot.digest[:12]}...) is not the map's robot "
                   f"(digest {smap.robot_digest[:12]}...)")
            if not embedded:
                raise SmapError(why)
    if not embedded:
        return None, why
    robot = robot_from_spec(embedded, smap.robot_digest)
    return robot, f"loaded from the spec embedded in the map ({why})"
