"""The Dask backend: a LocalCluster of 2 worker processes gives the process pool's map, box
for box; a scheduler that does not answer fails fast with its address in the message."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("distributed")

from smap_core.engine.compute import compute_map  # noqa: E402
from smap_core.errors import SmapError  # noqa: E402

KW = dict(scenario="spatial6-small", epsilon=0.05)


@pytest.mark.timeout(120)
def test_local_cluster_gives_the_same_map(tmp_path):
    pool = compute_map(**KW, workers=1)
    dask = compute_map(**KW, dask_local=2, checkpoint=tmp_path / "c.ckpt")
    np.testing.assert_array_equal(dask.lower, pool.lower)
    np.testing.assert_array_equal(dask.upper, pool.upper)
    np.testing.assert_array_equal(dask.status, pool.status)
    assert dask.stats["boxes_evaluated"] == pool.stats["boxes_evaluated"]


def test_unreachable_scheduler_fails_fast():
    t0 = time.monotonic()
    with pytest.raises(SmapError, match="tcp://127.0.0.1:9"):
        compute_map(**KW, scheduler="tcp://127.0.0.1:9")
    assert time.monotonic() - t0 < 30


def test_scheduler_and_local_are_exclusive():
    with pytest.raises(SmapError, match="not both"):
        compute_map(**KW, scheduler="tcp://127.0.0.1:9", dask_local=2)
