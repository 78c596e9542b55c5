"""Rewrite the robot digest of map files written before the digest rounded its numbers.

Run:  python scripts/redigest_maps.py data/*.h5

A robot's digest (``smap_core.robot.model.description_digest``) hashes its description with
every number to 10 decimals, the same on every machine; maps written before carry the
digest of the exact float64 numbers, which machines whose numpy or BLAS round differently
disagree on. For each file whose digest is not its robot's, the map's embedded robot spec (the
spec's TOML and URDF text, captured when it was computed) must equal the robot's as it
loads here, or, for a map of a preset robot (``spatial6``, ...) that embeds none, the
preset is the one shipped with this package: then the file is rewritten (atomically:
``SMap.save``) with the robot's digest, box for box and with the rest of its provenance.
Anything else is refused with one line.
"""

from __future__ import annotations

import sys

import smap_core
from smap_core.maps.robot_spec import capture_robot_spec


def main(paths: list[str]) -> int:
    status = 0
    for path in paths:
        smap = smap_core.load_map(path)
        robot = smap_core.load_robot(smap.robot)
        if smap.robot_digest == robot.digest:
            print(f"{path}: digest {robot.digest[:12]}... already")
            continue
        here = capture_robot_spec(robot)
        embedded = dict(smap.robot_spec or {})
        if embedded:
            same, why = here is not None and all(embedded.get(k) == here.get(k) for k in ("toml", "urdf")), "embedded spec identical"
        else:
            same, why = "/" not in smap.robot and not smap.robot.endswith(".toml"), "the shipped preset, no embedded spec"
        if not same:
            print(f"{path}: the embedded robot spec is not {smap.robot!r}'s as it loads here: left as it is")
            status = 2
            continue
        old = smap.robot_digest
        smap.robot_digest = robot.digest
        smap.save(path)
        back = smap_core.load_map(path)
        assert back.robot_digest == robot.digest and len(back) == len(smap)
        print(f"{path}: digest {old[:12]}... -> {robot.digest[:12]}... ({len(smap):,} boxes, {why})")
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
