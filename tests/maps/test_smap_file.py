"""The SMap container and the HDF5 map file: format 2 written and checked, format 1 still read."""

from __future__ import annotations

import json
import os
import warnings

import h5py
import numpy as np
import pytest

from smap_core.maps import h5io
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
    assert r.format_version == 2 and "map format 2 (checksummed" in r.summary()
    with h5py.File(path) as f:  # the schema of docs/map-format.md
        assert f.attrs["format"] == b"smap" and int(f.attrs["format_version"]) == 2
        assert sorted(f.attrs) == ["format", "format_version"]
        header = json.loads(f["header"][()].tobytes())
        assert header["joints"] == list(m.joints) and header["boxes"] == len(m)
        prov = json.loads(f["provenance"][()].tobytes())
        assert prov["robot"] == "spatial6" and prov["criterion"] == "am" and prov["seconds"] == 1.5
        assert prov["stats"]["evaluated"] == 1234 and prov["created"] == m.created
        assert f["boxes_lower"].compression == "gzip" and f["boxes_lower"].chunks is not None
        assert f["boxes_status"].dtype == np.uint8 and f["searched"].dtype == np.uint8

        def no_vlen_and_all_checked(name, obj):
            assert all(getattr(v, "dtype", np.dtype("S1")).kind != "O" for v in obj.attrs.values()), name
            if isinstance(obj, h5py.Dataset):
                assert obj.fletcher32 and obj.dtype.kind != "O", name

        f.visititems(no_vlen_and_all_checked)


def test_boxes_are_sorted_spatially_and_indexed(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(h5io, "ROWS_PER_CHUNK", 64)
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
    monkeypatch.setattr(h5io, "ROWS_PER_CHUNK", 64)
    m = make_map()
    path = tmp_path / "map.h5"
    m.save(path)
    reads = []
    original = h5io._read_rows

    def spy(f, rlo, rhi, *args, **kw):
        out = original(f, rlo, rhi, *args, **kw)
        reads.append(len(out[0]))
        return out

    monkeypatch.setattr(h5io, "_read_rows", spy)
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

    monkeypatch.setattr(h5io, "_write", broken)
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
        f.attrs["format_version"] = 3
    with pytest.raises(SmapError, match="version 3"):
        load_map(tmp_path / "c.h5")
    with pytest.raises(SmapError, match="does not exist"):
        load_map(tmp_path / "none.h5")
    with h5py.File(tmp_path / "d.h5", "w") as f:
        f.attrs["format"] = "smap"
        f.attrs["format_version"] = 1
    with pytest.raises(SmapError, match="lacks"), pytest.warns(h5io.UncheckedMapWarning):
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


def _write_format_1(path, m: SMap) -> None:
    """The layout of map format 1, as smap wrote it before format 2 (text as variable-length strings)."""
    with h5py.File(path, "w") as f:
        f.attrs["format"] = "smap"
        f.attrs["format_version"] = np.int64(1)
        f.attrs["robot"] = m.robot
        f.attrs["robot_digest"] = m.robot_digest
        f.attrs.create("joints", np.array(m.joints, dtype=object), dtype=h5py.string_dtype())
        for key in ("criterion", "singularity", "created", "software_version"):
            f.attrs[key] = getattr(m, key)
        f.attrs["epsilon"] = m.epsilon
        f.attrs["initial_splits"] = m.initial_splits
        f.attrs["box_order"] = "morton"
        f["search_lower"], f["search_upper"], f["searched"] = m.search_lower, m.search_upper, m.searched.astype(np.uint8)
        f.create_dataset("boxes_lower", data=m.lower, chunks=(64, 1), compression="gzip")
        f.create_dataset("boxes_upper", data=m.upper, chunks=(64, 1), compression="gzip")
        f.create_dataset("boxes_status", data=m.status, chunks=(64,), compression="gzip")
        g = f.create_group("index")
        g.attrs["rows_per_chunk"] = 64
        starts = np.arange(0, len(m), 64)
        g["chunk_lower"] = np.minimum.reduceat(m.lower, starts, axis=0)
        g["chunk_upper"] = np.maximum.reduceat(m.upper, starts, axis=0)
        st = f.create_group("stats")
        st["boxes_per_level"] = np.asarray(m.stats["boxes_per_level"])
        st.attrs["seconds"], st.attrs["workers"], st.attrs["scenario"] = 1.5, 2, "spatial6"
        st.attrs["evaluated"] = 1234


def test_format_1_still_loads_with_one_warning(tmp_path) -> None:
    m = make_map()
    path = tmp_path / "old.h5"
    _write_format_1(path, m)
    with pytest.warns(h5io.UncheckedMapWarning, match="format 1, without checksums") as rec:
        r = load_map(path)
    assert len([w for w in rec if issubclass(w.category, h5io.UncheckedMapWarning)]) == 1
    np.testing.assert_array_equal(r.lower, m.lower)
    np.testing.assert_array_equal(r.status, m.status)
    assert r.joints == m.joints and r.robot_digest == m.robot_digest and r.created == m.created
    assert r.provenance.seconds == 1.5 and r.provenance.workers == 2 and r.provenance.scenario == "spatial6"
    assert r.stats["evaluated"] == 1234 and r.format_version == 1 and "unchecked" in r.summary()
    with pytest.warns(h5io.UncheckedMapWarning):
        part = SMap.read_region(path, np.full(4, 0.2), np.full(4, 0.4))
    keep = np.all((m.lower <= 0.4) & (m.upper >= 0.2), axis=1)
    assert len(part) == keep.sum() > 0
    r.save(tmp_path / "new.h5")  # rewritten in format 2: the same boxes and provenance
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = load_map(tmp_path / "new.h5")
    np.testing.assert_array_equal(again.upper, m.upper)
    assert again.provenance.to_json() == r.provenance.to_json()


def _flip(path, offset: int, count: int = 4) -> None:
    data = bytearray(path.read_bytes())
    for i in range(offset, offset + count):
        data[i] ^= 0x5A
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("dataset", ["boxes_lower", "boxes_status", "provenance", "header", "index/chunk_sha256",
                                     "search_upper", "cloud"])
def test_damage_to_any_dataset_is_one_line(tmp_path, dataset) -> None:
    path = tmp_path / "m.h5"
    make_map().save(path)
    with h5py.File(path) as f:
        chunk = f[dataset].id.get_chunk_info(0)
    _flip(path, chunk.byte_offset + chunk.size // 2)
    with pytest.raises(SmapError, match=f"is damaged: cannot read dataset '{dataset}'") as exc:
        load_map(path)
    assert "\n" not in str(exc.value)


def test_box_digest_is_checked_on_load_and_by_region(tmp_path) -> None:
    m = make_map()
    path = tmp_path / "m.h5"
    m.save(path)
    other = m.subset(np.arange(len(m)))
    object.__setattr__(other, "upper", np.array(other.upper))  # a changed bound, written with valid checksums
    other.upper[3, 1] = np.nextafter(other.upper[3, 1], 2.0)
    good = h5io._write

    def write_with_old_digest(f, smap):
        good(f, smap)
        with h5py.File(path) as old:
            for name in ("header", "index/chunk_sha256"):
                del f[name]
                if name == "header":
                    h5io.write_text(f, "header", old["header"][()].tobytes().decode())
                else:
                    h5io.checked_dataset(f["index"], "chunk_sha256", old[name][()])

    bad = tmp_path / "bad.h5"
    h5io.save(other, bad, write=write_with_old_digest)
    with pytest.raises(SmapError, match="bad.h5' is damaged: its boxes do not match their SHA-256 digest"):
        load_map(bad)
    with pytest.raises(SmapError, match="boxes of chunk 0 do not match their SHA-256 digest"):
        SMap.read_region(bad, m.search_lower, m.search_upper)


def test_provenance_is_one_value_passed_on(tmp_path) -> None:
    m = make_map()
    p = m.provenance
    assert p.robot == "spatial6" and p.seconds == 1.5 and p.workers == 2 and "seconds" not in p.stats
    assert m.stats["seconds"] == 1.5 and m.stats["evaluated"] == 1234
    with pytest.raises(Exception):  # frozen
        p.robot = "x"  # type: ignore[misc]
    sub = m.subset(m.status == 2)
    assert sub.provenance is p
    same = SMap(m.lower, m.upper, m.status, joints=m.joints, search_lower=m.search_lower,
                search_upper=m.search_upper, provenance=p)
    assert same.provenance is p and same.criterion == "am"
    with pytest.raises(TypeError, match="robbot"):
        SMap(m.lower, m.upper, joints=m.joints, search_lower=m.search_lower, search_upper=m.search_upper, robbot="x")
    with pytest.raises(SmapError, match="singularity"):
        SMap(m.lower, m.upper, joints=m.joints, search_lower=m.search_lower, search_upper=m.search_upper,
             singularity="maybe")
    m.save(tmp_path / "m.h5")
    back = load_map(tmp_path / "m.h5").provenance
    assert back.to_json() == p.to_json()
    np.testing.assert_array_equal(back.cloud, p.cloud)
    np.testing.assert_array_equal(back.stats["boxes_per_level"], p.stats["boxes_per_level"])
