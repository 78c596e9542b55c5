"""Digests of the maps of the scenarios the CI runs, as an engine computes them.

``python tests/engine/engine_digests.py OUT.json [ENGINE]`` computes each case of ``CASES`` in this
process (one worker) with the engine on ``PYTHONPATH`` and writes, per case, the number of
boxes, the boxes evaluated, the certified fraction and a SHA-256 of the boxes and statuses
in the map's order. It uses only ``compute_map``'s keyword call, which every engine since
the keyword API has, so the same script digests an older engine's maps::

    git archive 14e7a74 | tar -x -C /tmp/engine-14e7a74
    cd /tmp/engine-14e7a74 && PYTHONPATH=$PWD python /path/to/tests/engine/engine_digests.py \
        /path/to/tests/engine/data/engine_14e7a74_digests.json 14e7a74

``tests/engine/test_same_maps.py`` recomputes every case with the current engine and
compares it with the stored digests.
"""

from __future__ import annotations

import hashlib
import json
import sys
import warnings

CASES: dict[str, dict] = {
    "planar3-coarse": dict(scenario="planar3", epsilon=0.04, initial_splits=6, criterion="pc2"),
    "planar3-0.1": dict(scenario="planar3", epsilon=0.1, criterion="pc2"),
    "planar3-ia": dict(robot="planar3", lower=[-1.0, -1.0, -0.6], upper=[1.0, 1.0, 0.6], epsilon=0.06, initial_splits=3,
                       search_last=True, criterion="ia"),
    "spatial6-small": dict(scenario="spatial6-small", criterion="pc2"),
    "spatial6-small-0.05": dict(scenario="spatial6-small", epsilon=0.05, criterion="pc2"),
    "spatial6-small-pa2": dict(scenario="spatial6-small", criterion="pa2"),
    "spatial6-small-no-prepass": dict(scenario="spatial6-small", epsilon=0.05, prepass=False, criterion="pc2"),
    "spatial6-small-pruned": dict(scenario="spatial6-small", epsilon=0.05, prune=dict(starts=20_000, levels=1), criterion="pc2"),
    "spatial6-small-tasks-8": dict(scenario="spatial6-small", epsilon=0.05, task_size=8, unit_budget=64, criterion="pc2"),
    "spatial7-small": dict(scenario="spatial7-small", criterion="pr2"),
    "ur5-spacecraft-small": dict(scenario="docs/examples/ur5-spacecraft-small.toml", criterion="pc2"),
    "planar3": dict(scenario="planar3", criterion="pc2"),
    "spatial6": dict(scenario="spatial6", criterion="pc2"),
}
"""Name -> ``compute_map`` keywords (``prune``: ``PruneOptions`` fields). Each names the
criterion that was the scenario's default at 14e7a74 (``pc2``; ``pr2`` for a redundant arm),
which the digests were computed with."""


def digest(smap) -> dict:
    """What two equal maps share: box count, evaluations, certified fraction, SHA-256 of the boxes."""
    import numpy as np

    h = hashlib.sha256()
    for a in (smap.lower, smap.upper, smap.status):
        h.update(np.ascontiguousarray(a).tobytes())
    return {"boxes": int(len(smap.status)), "boxes_evaluated": int(smap.stats["boxes_evaluated"]),
            "certified_fraction": float(smap.stats["certified_fraction"]), "sha256": h.hexdigest()}


def old_call(kw: dict):
    """The case computed through ``compute_map``'s keyword call (one worker)."""
    try:
        from smap_core.engine.compute import PruneOptions, compute_map
    except ImportError:  # pragma: no cover - the flat layout of older commits
        from smap_core.compute import PruneOptions, compute_map
    kw = dict(kw)
    if "prune" in kw:
        kw["prune"] = PruneOptions(**kw["prune"])
    scenario = kw.pop("scenario", None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return compute_map(scenario, workers=1, **kw)


def main(out: str, engine: str) -> None:
    from smap_core import __version__

    result = {"software_version": __version__, "engine": engine, "cases": {}}
    for name, kw in CASES.items():
        result["cases"][name] = digest(old_call(kw))
        print(name, result["cases"][name], flush=True)
    with open(out, "w") as f:
        json.dump(result, f, indent=1, sort_keys=True)
        f.write("\n")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "(unnamed)")
