"""The SMap container and the HDF5 map file, format version 1."""

from __future__ import annotations

import os

import h5py
import numpy as np
import pytest

import smap_core.maps.smap as smap_module
from smap_core.errors import SmapError
from smap_core.maps.smap import SMap, load_map, synthetic_map


def make_map(n: int = 4, **kw) -> SMap:
    base = synthetic_map(n, epsilon=0.13)
    rng = np.random.default_rng(0)
    status = rng.integers(0, 3, len(base)).astype(np.uint8)
    return SMap(base.lower, base.upper, status, joints=[f"panda_joint{i + 1}" for i in range(n)],
                search_lower=base.search_lower, search_upper=base.search_upper, robot="spatial6",
                robot_digest="ab" * 32, criterion="am", epsilon=0.13, initial_splits=5,
                stats={"boxes_per_level": np.arange(7), "seconds": 1.5, "workers": 2, "criterion": "am",
                       "evaluated": 1234},
                cloud=rng.uniform(0, 1, (10, n)), **kw)


def test_round_trip(tmp_path) -> None:
    m = make_map()
    path = tmp_path / "map.h5"
    m.save(path)
    r = load_map(path)
    np.testing.assert_array_equal(r.lower, m.lower)
    np.testing.assert_array_equal(r.upper, m.upper)
    np.testing.assert_array_equal(r.status, m.status)
    np.testing.assert_array_equal(r.search_lower, m.search_lower)
    np.testing.assert_array_equal(r.searched, m.searched)
    np.testing.assert_array_equal(r.cloud, m.cloud)
    assert r.joints == m.joints and r.robot == "spatial6" and r.robot_digest == "ab" * 32
    assert r.criterion == "am" and r.epsilon == 0.13 and r.initial_splits == 5 and r.created == m.created
    assert r.stats["seconds"] == 1.5 and r.stats["workers"] == 2 and r.stats["evaluated"] == 1234
    np.testing.assert_array_equal(r.stats["boxes_per_level"], np.arange(7))
    q = np.random.default_rng(1).uniform(0, 1, (50, 4))
    np.testing.assert_array_equal(r.distance(q), m.distance(q))
    with h5py.File(path) as f:  # the schema of docs/conventions.md
        assert f.attrs["format"] == "smap" and int(f.attrs["format_version"]) == 1
        assert list(f.attrs["joints"]) == list(m.joints)
        assert f["boxes_lower"].compression == "gzip" and f["boxes_lower"].chunks is not None
        assert f["boxes_status"].dtype == np.uint8 and f["searched"].dtype == np.uint8
        assert f["stats"].attrs["criterion"] == "am"
        for key in ("robot", "robot_digest", "criterion", "epsilon", "initial_splits", "created",
                    "software_version"):
            assert key in f.attrs


def test_boxes_are_sorted_spatially_and_indexed(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(smap_module, "ROWS_PER_CHUNK", 64)
    m = make_map()
    path = tmp_path / "map.h5"
    m.save(path)
    with h5py.File(path) as f:
        clo, chi = f["index/chunk_lower"][()], f["index/chunk_upper"][()]
        rows = int(f["index"].attrs["rows_per_chunk"])
        lo, hi = f["boxes_lower"][()], f["boxes_upper"][()]
    assert rows == 64 and len(clo) == -(-len(m) // 64)
    for c in range(len(clo)):  # each chunk's bounding box encloses its rows
        assert np.all(lo[c * rows:(c + 1) * rows] >= clo[c]) and np.all(hi[c * rows:(c + 1) * rows] <= chi[c])
    # Morton order keeps chunks compact: their boxes are far smaller than the search box
    assert np.median(np.prod(chi - clo, axis=1)) < 0.2


def test_read_region_matches_filter_and_reads_few_chunks(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(smap_module, "ROWS_PER_CHUNK", 64)
    m = make_map()
    path = tmp_path / "map.h5"
    m.save(path)
    reads = []
    original = smap_module._read_rows

    def spy(f, rlo, rhi):
        out = original(f, rlo, rhi)
        reads.append(len(out[0]))
        return out

    monkeypatch.setattr(smap_module, "_read_rows", spy)
    rlo, rhi = np.array([0.2, 0.1, 0.3, 0.0]), np.array([0.5, 0.4, 0.45, 1.0])
    r = SMap.read_region(path, rlo, rhi)
    keep = np.all((m.lower <= rhi) & (m.upper >= rlo), axis=1)
    assert keep.sum() > 0
    got = {tuple(x) for x in np.hstack([r.lower, r.upper])}
    want = {tuple(x) for x in np.hstack([m.lower[keep], m.upper[keep]])}
    assert got == want
    assert reads[0] < len(m) / 2  # only chunks meeting the region were read
    assert r.region is not None
    with pytest.raises(SmapError, match="shape"):
        SMap.read_region(path, [0, 0], [1, 1])


def test_atomic_write_leaves_nothing_on_failure(tmp_path, monkeypatch) -> None:
    m = make_map()
    path = tmp_path / "map.h5"
    m.save(path)
    before = path.read_bytes()

    def broken(f, smap):
        f.attrs["format"] = "smap"
        f.create_dataset("boxes_lower", data=smap.lower)
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(smap_module, "_write", broken)
    with pytest.raises(RuntimeError, match="disk on fire"):
        m.save(path)
    assert path.read_bytes() == before  # the old file is untouched
    with pytest.raises(RuntimeError):
        m.save(tmp_path / "new.h5")
    assert sorted(os.listdir(tmp_path)) == ["map.h5"]  # no temporary file, no half-written map


def test_missing_folder_is_an_error(tmp_path) -> None:
    with pytest.raises(SmapError, match="does not exist"):
        make_map().save(tmp_path / "no" / "map.h5")


def test_foreign_and_other_version_files_are_refused(tmp_path) -> None:
    text = tmp_path / "a.h5"
    text.write_text("not hdf5")
    with pytest.raises(SmapError, match="not an HDF5 file"):
        load_map(text)
    with h5py.File(tmp_path / "b.h5", "w") as f:
        f.attrs["format"] = "other"
    with pytest.raises(SmapError, match="not a smap map file"):
        load_map(tmp_path / "b.h5")
    make_map().save(tmp_path / "c.h5")
    with h5py.File(tmp_path / "c.h5", "a") as f:
        f.attrs["format_version"] = 2
    with pytest.raises(SmapError, match="version 2"):
        load_map(tmp_path / "c.h5")
    with pytest.raises(SmapError, match="does not exist"):
        load_map(tmp_path / "none.h5")
    with h5py.File(tmp_path / "d.h5", "w") as f:
        f.attrs["format"] = "smap"
        f.attrs["format_version"] = 1
    with pytest.raises(SmapError, match="lacks"):
        load_map(tmp_path / "d.h5")


def test_constructor_validates() -> None:
    good = dict(joints=["a", "b"], search_lower=[0, 0], search_upper=[1, 1])
    with pytest.raises(SmapError, match=r"\(M, 2\)"):
        SMap(np.zeros((3, 3)), np.ones((3, 3)), **good)
    with pytest.raises(SmapError, match="lower > upper"):
        SMap([[0.5, 0.5]], [[0.4, 0.6]], **good)
    with pytest.raises(SmapError, match="outside the search box"):
        SMap([[0.5, 0.5]], [[1.5, 0.6]], **good)
    with pytest.raises(SmapError, match="status"):
        SMap([[0.1, 0.1]], [[0.2, 0.2]], [7], **good)
    with pytest.raises(SmapError, match="joints"):
        SMap([[0.1, 0.1]], [[0.2, 0.2]], joints=["a"], search_lower=[0, 0], search_upper=[1, 1])
    with pytest.raises(SmapError, match="finite"):
        SMap([[np.nan, 0.1]], [[0.2, 0.2]], **good)
    m = SMap([[0.1, 0.1]], [[0.2, 0.2]], **good)
    assert m.status.dtype == np.uint8 and list(m.searched) == [True, True] and len(m) == 1
    with pytest.raises(ValueError):  # arrays are read-only
        m.lower[0, 0] = 3.0


def test_file_size_per_200k_boxes_in_6d(tmp_path) -> None:
    """The paper's figure: ~200k boxes in 2.5 MB compressed; ours must not be larger."""
    unit = synthetic_map(6, epsilon=0.13, search_upper=np.array([1, 1, 1, 1.2, 1.2, 1]))
    lo = np.array([0, -np.pi / 2, -2 * np.pi / 15, 0, np.pi / 12, 0])  # spatial6's region, radians
    span = np.array([np.pi / 4, np.pi / 3, np.pi / 30, np.pi / 20, 5 * np.pi / 12, 0]) / unit.search_upper
    span[5] = 0.0  # panda_joint7 held at 0
    m = SMap(lo + unit.lower * span, lo + unit.upper * span, joints=[f"j{i}" for i in range(6)],
             search_lower=lo, search_upper=lo + unit.search_upper * span)
    assert len(m) > 100_000
    path = tmp_path / "big.h5"
    m.save(path)
    per_200k = os.path.getsize(path) / len(m) * 200_000
    assert per_200k <= 2.5e6, f"{per_200k / 1e6:.2f} MB per 200k boxes"


def test_empty_rank_map_round_trip(tmp_path) -> None:
    """A search box certified free everywhere: no box. It saves, loads and answers queries."""
    n = 7
    m = SMap(np.zeros((0, n)), np.zeros((0, n)), np.zeros(0, np.uint8), joints=[f"panda_joint{i + 1}" for i in range(n)],
             search_lower=np.zeros(n), search_upper=np.ones(n), robot="spatial7", robot_digest="cd" * 32,
             criterion="pr2", epsilon=0.1, initial_splits=2, singularity="rank")
    path = tmp_path / "empty.h5"
    m.save(path)
    r = load_map(path)
    assert len(r) == 0 and r.n == n and r.singularity == "rank"
    assert "rank J* < 6" in r.summary() and "0 boxes" in r.summary()
    q = np.full((3, n), 0.5)
    assert np.all(np.isinf(r.distance(q)))
    assert not np.any(r.contains(q))
    part = SMap.read_region(path, np.zeros(n), np.ones(n))
    assert len(part) == 0
