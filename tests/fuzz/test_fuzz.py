"""Random damage to every file smap reads: refused in one line or read to the undamaged result,
never a hang (watchdog) or a traceback (tests/fuzz/fuzzing.py; benchmarks/bench_fuzz.py runs 10,000)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

import fuzzing  # noqa: E402

COUNT = 300
SEED = 20261221


def test_mutations_damage_as_described() -> None:
    rng = np.random.default_rng(0)
    data = rng.integers(0, 256, 2048, dtype=np.uint8).tobytes()
    for kind in fuzzing.MUTATIONS:
        for _ in range(20):
            out, what = fuzzing.mutate(data, rng, kind)
            assert out != data, (kind, what)
            if kind == "truncate":
                assert len(out) < len(data) and data.startswith(out)
            elif kind == "append":
                assert len(out) > len(data) and out.startswith(data)
            else:
                assert len(out) == len(data)
            if kind == "swap" and "swap" in what:
                assert sorted(out) == sorted(data)


def test_a_few_hundred_mutations_of_every_file_kind(tmp_path) -> None:
    report = fuzzing.run(COUNT, SEED, timeout=10.0, folder=tmp_path)
    print(report.table())
    kinds = {k for k, _ in report.counts}
    assert {"map", "map-region", "ckpt-part", "ckpt-units", "ckpt-problem", "robot-spec", "scenario"} <= kinds
    assert sum(report.counts.values()) == COUNT
    assert not report.findings, "\n".join(map(str, report.findings[:10]))
    for kind in ("map", "ckpt-part"):  # the damage is seen, not only survived
        assert report.counts[(kind, "refused")] > 0
