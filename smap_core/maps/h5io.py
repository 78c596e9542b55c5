"""The HDF5 map file: writing format 2, reading formats 2 and 1 (docs/map-format.md).

Format 2 is *checked*: every dataset carries HDF5's Fletcher-32 checksum filter (a
damaged chunk fails to read), the file's metadata is written with libhdf5's 1.10 object
versions (their headers and chunk indexes carry checksums), the boxes' SHA-256 digest is
stored beside them and compared on load (and each chunk's digest on a region read), and no
text is stored as a variable-length string (libhdf5 can hang on a damaged one): text is a
uint8 dataset of UTF-8 bytes, with the checksum filter, and the two identifying attributes
``format`` and ``format_version`` are fixed-size.  Format 1 files still load, with one
``UncheckedMapWarning`` line: they have none of these checks.

The helpers ``checked_dataset``, ``write_text``, ``read_text`` and ``digest`` are shared
with the engine's checkpoint files.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from smap_core.errors import SmapError
from smap_core.maps.provenance import KEYWORDS, Provenance, dumps, provenance_from_json

FORMAT = "smap"
FORMAT_VERSION = 2
"""The version this smap writes; it reads 1 and 2."""
READ_VERSIONS = (1, 2)
ROWS_PER_CHUNK = 16384
"""Rows per HDF5 chunk of the box datasets, and per entry of the coarse index."""
LIBVER = ("v110", "latest")
"""libhdf5 object versions of the files written: checksummed headers and chunk indexes."""

_GZIP_LEVEL = 6
# Column chunks without shuffle: a Morton-sorted dyadic map repeats few distinct values per
# column, which gzip finds as whole 8-byte matches (measured: ~0.3 MB per 200k 6-D boxes
# against ~4 MB for row chunks with shuffle; docs/map-format.md).
_V1_DATASETS = {"search_lower", "search_upper", "searched", "boxes_lower", "boxes_upper", "boxes_status",
                "index/chunk_lower", "index/chunk_upper"}


class UncheckedMapWarning(UserWarning):
    """A map file of format 1: no checksums, so damage to it may go unnoticed."""


@dataclass(frozen=True)
class MapParts:
    """What a map file holds, before it becomes an ``SMap`` (``smap_core.maps.smap``)."""

    lower: np.ndarray
    upper: np.ndarray
    status: np.ndarray
    joints: tuple[str, ...]
    search_lower: np.ndarray
    search_upper: np.ndarray
    searched: np.ndarray
    provenance: Provenance
    morton: bool
    """The boxes are in Morton order (``box_order``)."""
    version: int
    """The file's format version."""


# --------------------------------------------------------------------------- checked primitives


def checked_dataset(group: Any, name: str, data: Any, *, chunks: tuple[int, ...] | None = None,
                    compression: str | None = None, level: int | None = None, shuffle: bool = False) -> Any:
    """A dataset with the Fletcher-32 checksum filter (so chunked); an empty one stays resizable.

    ``chunks`` defaults to the whole array (at most 2**16 rows); ``compression`` is an h5py
    filter name (``"gzip"`` with ``level``, ``"lzf"``) or None.
    """
    data = np.asarray(data)
    if data.ndim == 0:
        data = data.reshape(1)
    shape = data.shape
    opts: dict[str, Any] = {"fletcher32": True}
    if compression:
        opts["compression"] = compression
        if level is not None:
            opts["compression_opts"] = level
        opts["shuffle"] = shuffle
    if data.size == 0:  # HDF5 refuses chunks larger than fixed dimensions: the first one grows
        inner = tuple(max(1, s) for s in shape[1:])
        maxshape = (None,) + tuple(None if s == 0 else s for s in shape[1:])
        return group.create_dataset(name, shape=shape, dtype=data.dtype, maxshape=maxshape,
                                    chunks=(1,) + inner, **opts)
    if chunks is None:
        chunks = (min(shape[0], 65536),) + shape[1:]
    chunks = tuple(max(1, min(c, s)) for c, s in zip(chunks, shape))
    return group.create_dataset(name, data=data, chunks=chunks, **opts)


def write_text(group: Any, name: str, text: str) -> None:
    """``text`` as a checksummed, compressed uint8 dataset of its UTF-8 bytes."""
    raw = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    checked_dataset(group, name, raw, compression="gzip", level=_GZIP_LEVEL)


def read_text(group: Any, name: str) -> str:
    """The text of a ``write_text`` dataset; ValueError if it is not such a dataset or not UTF-8."""
    ds = group[name]
    if ds.dtype != np.uint8 or ds.ndim != 1:
        raise ValueError(f"{name!r} is not a text dataset")
    return ds[()].tobytes().decode("utf-8")


def digest(*arrays: np.ndarray) -> str:
    """SHA-256 (hex) of the arrays' shapes, dtypes and little-endian C-order bytes."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        h.update(f"{a.dtype.str}{a.shape};".encode())
        if a.size:
            h.update(a.reshape(-1).view(np.uint8))  # no copy
    return h.hexdigest()


def _chunk_digests(lower: np.ndarray, upper: np.ndarray, status: np.ndarray, rows: int) -> np.ndarray:
    """(C, 32) uint8: SHA-256 of each chunk's rows of the three box arrays."""
    m = len(status)
    out = np.zeros((len(range(0, m, rows)), 32), dtype=np.uint8)
    for c, a in enumerate(range(0, m, rows)):
        b = min(m, a + rows)
        out[c] = np.frombuffer(bytes.fromhex(digest(lower[a:b], upper[a:b], status[a:b])), dtype=np.uint8)
    return out


# --------------------------------------------------------------------------- writing


def save(smap: Any, path: str | os.PathLike, write: Callable[[Any, Any], None] | None = None) -> None:
    """Write ``smap`` (an ``SMap``) to ``path`` in format 2, atomically (temporary file, rename)."""
    import h5py

    write = write or _write
    path = Path(path)
    folder = path.parent
    if not folder.is_dir():
        raise SmapError(f"output folder {str(folder)!r} does not exist")
    if path.is_dir():
        raise SmapError(f"output path {str(path)!r} is a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise SmapError(f"cannot write in {str(folder)!r}: {exc.strerror or exc}") from exc
    os.close(fd)
    try:
        with h5py.File(tmp, "w", libver=LIBVER) as f:
            write(f, smap)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; a map is an ordinary file
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise SmapError(f"cannot write {str(path)!r}: {exc}".splitlines()[0]) from exc
        raise


def _write(f: Any, smap: Any) -> None:
    """The objects of format 2 (docs/map-format.md) in the open file ``f``."""
    n, m = smap.n, len(smap)
    prov: Provenance = smap.provenance
    f.attrs["format"] = np.bytes_(FORMAT)  # fixed-size, like every attribute of format 2
    f.attrs["format_version"] = np.int64(FORMAT_VERSION)
    rows = max(1, min(ROWS_PER_CHUNK, m))
    header = {
        "joints": list(smap.joints),
        "box_order": "morton" if smap._sorted else "as-given",
        "boxes": m,
        "boxes_sha256": digest(smap.lower, smap.upper, smap.status),
        "rows_per_chunk": rows,
    }
    write_text(f, "header", dumps(header))
    write_text(f, "provenance", dumps(prov.to_json()))
    checked_dataset(f, "search_lower", smap.search_lower)
    checked_dataset(f, "search_upper", smap.search_upper)
    checked_dataset(f, "searched", smap.searched.astype(np.uint8))
    box = dict(compression="gzip", level=_GZIP_LEVEL, shuffle=False)
    checked_dataset(f, "boxes_lower", smap.lower, chunks=(rows, 1), **box)
    checked_dataset(f, "boxes_upper", smap.upper, chunks=(rows, 1), **box)
    checked_dataset(f, "boxes_status", smap.status, chunks=(rows,), **box)
    # coarse index: the bounding box and digest of each chunk of rows (docs/map-format.md)
    g = f.create_group("index")
    g.attrs["rows_per_chunk"] = np.int64(rows)
    starts = np.arange(0, m, rows)
    if m:
        clo = np.minimum.reduceat(smap.lower, starts, axis=0)
        chi = np.maximum.reduceat(smap.upper, starts, axis=0)
    else:
        clo = chi = np.zeros((0, n))
    checked_dataset(g, "chunk_lower", clo)
    checked_dataset(g, "chunk_upper", chi)
    checked_dataset(g, "chunk_sha256", _chunk_digests(smap.lower, smap.upper, smap.status, rows))
    st = f.create_group("stats")
    for key, value in prov.stats.items():
        if np.ndim(value) > 0:
            checked_dataset(st, key, np.asarray(value))
    if prov.robot_spec:
        write_text(f, "robot_spec", dumps(dict(prov.robot_spec)))
    if prov.cloud is not None:
        checked_dataset(f, "cloud", prov.cloud, chunks=(ROWS_PER_CHUNK, 1), compression="gzip",
                        level=_GZIP_LEVEL, shuffle=True)


# --------------------------------------------------------------------------- reading


def _text(value: Any) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _damaged(path: Path, what: str, exc: BaseException) -> SmapError:
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    detail = text.splitlines()[0] if text else type(exc).__name__
    return SmapError(f"{str(path)!r} is damaged: cannot read {what} ({detail})")


_READ_ERRORS = (OSError, RuntimeError, KeyError, ValueError, TypeError, AttributeError, IndexError,
                OverflowError, MemoryError, UnicodeDecodeError, json.JSONDecodeError)


def _data(f: Any, name: str, path: Path, sel: Any = ()) -> np.ndarray:
    """Dataset ``name`` (or rows ``sel`` of it) of an open map file; a missing or unreadable
    dataset (a failing gzip or checksum filter, a broken chunk index) is a one-line ``SmapError``."""
    try:
        present = name in f
    except _READ_ERRORS as exc:
        raise _damaged(path, f"dataset {name!r}", exc) from exc
    if not present:
        which = "v1 and v2" if name in _V1_DATASETS else "v2"
        raise SmapError(f"{str(path)!r} lacks the dataset {name!r} of map format {which}")
    try:
        ds = f[name]
        if not hasattr(ds, "dtype"):
            raise ValueError("not a dataset")
        return ds[sel]
    except _READ_ERRORS as exc:
        raise _damaged(path, f"dataset {name!r}", exc) from exc


def _has(f: Any, name: str, path: Path) -> bool:
    """Whether the open file has the object ``name``; a damaged link table is a one-line ``SmapError``."""
    try:
        return name in f
    except _READ_ERRORS as exc:
        raise _damaged(path, f"the object {name!r}", exc) from exc


def _json(f: Any, name: str, path: Path) -> dict:
    if not _has(f, name, path):
        raise SmapError(f"{str(path)!r} lacks the dataset {name!r} of map format v2")
    try:
        out = json.loads(read_text(f, name))
    except _READ_ERRORS as exc:
        raise _damaged(path, f"dataset {name!r}", exc) from exc
    if not isinstance(out, dict):
        raise SmapError(f"{str(path)!r} is damaged: dataset {name!r} is not a JSON object")
    return out


def read(path: str | os.PathLike, region: tuple[Any, Any] | None) -> MapParts:
    """The parts of the map file ``path`` (all boxes, or those meeting ``region``); SmapError if unusable."""
    import h5py

    path = Path(path)
    if not path.exists():
        raise SmapError(f"map file {str(path)!r} does not exist")
    if path.is_dir():
        raise SmapError(f"{str(path)!r} is a folder, not a map file")
    try:
        f = h5py.File(path, "r")
    except _READ_ERRORS as exc:
        try:
            hdf5 = h5py.is_hdf5(path)
        except _READ_ERRORS:
            hdf5 = False
        if hdf5:
            raise _damaged(path, "the HDF5 file structure", exc) from exc
        raise SmapError(f"{str(path)!r} is not an HDF5 file") from exc
    with f:
        try:
            version = f.attrs.get("format_version", None)  # a fixed-size integer in every version
            if version is not None:
                version = int(np.asarray(version).reshape(-1)[0]) if np.size(version) == 1 else None
            fmt = _text(f.attrs.get("format", "")) if version in READ_VERSIONS else None
        except _READ_ERRORS as exc:
            raise _damaged(path, "the file attributes", exc) from exc
        if version in READ_VERSIONS and fmt != FORMAT:
            raise SmapError(f"{str(path)!r} is not a smap map file (format attribute {fmt!r}, expected 'smap')")
        if version not in READ_VERSIONS:
            try:
                fmt = _text(f.attrs.get("format", ""))
            except _READ_ERRORS as exc:
                raise _damaged(path, "the file attributes", exc) from exc
            if fmt != FORMAT:
                raise SmapError(f"{str(path)!r} is not a smap map file (format attribute {fmt!r}, expected 'smap')")
            raise SmapError(f"{str(path)!r} has map format version {version}, this smap reads versions 1 and 2")
        rlo = rhi = None
        if region is not None:
            n = _data(f, "search_lower", path).shape[0]
            rlo = np.asarray(region[0], dtype=np.float64)
            rhi = np.asarray(region[1], dtype=np.float64)
            if rlo.shape != (n,) or rhi.shape != (n,):
                raise SmapError(f"region bounds must have shape ({n},), got {rlo.shape} and {rhi.shape}")
            if np.any(rlo > rhi) or not np.all(np.isfinite(rlo)) or not np.all(np.isfinite(rhi)):
                raise SmapError("region must have finite bounds with lower <= upper")
        if version == 1:
            return _read_v1(f, path, rlo, rhi)
        return _read_v2(f, path, rlo, rhi)


def _read_v2(f: Any, path: Path, rlo: np.ndarray | None, rhi: np.ndarray | None) -> MapParts:
    header = _json(f, "header", path)
    prov_json = _json(f, "provenance", path)
    search_lower = _data(f, "search_lower", path)
    search_upper = _data(f, "search_upper", path)
    searched = _data(f, "searched", path).astype(bool)
    try:
        joints = tuple(str(j) for j in header["joints"])
        m = int(header["boxes"])
        rows = int(header["rows_per_chunk"])
        box_digest = str(header["boxes_sha256"])
        morton = header.get("box_order") == "morton"
    except (KeyError, TypeError, ValueError) as exc:
        raise SmapError(f"{str(path)!r} is damaged: malformed header ({exc})".splitlines()[0]) from None
    if rlo is None:
        lower, upper, status = (_data(f, k, path) for k in ("boxes_lower", "boxes_upper", "boxes_status"))
        _data(f, "index/chunk_lower", path), _data(f, "index/chunk_upper", path)  # damage found now
        _data(f, "index/chunk_sha256", path)
        if len(status) != m or digest(lower, upper, status) != box_digest:
            raise SmapError(f"{str(path)!r} is damaged: its boxes do not match their SHA-256 digest")
    else:
        lower, upper, status = _read_rows(f, rlo, rhi, path, rows=rows, m=m)
        meet = np.all((lower <= rhi) & (upper >= rlo), axis=1)
        lower, upper, status = lower[meet], upper[meet], status[meet]
    array_stats: dict[str, Any] = {}
    if _has(f, "stats", path):
        try:
            names = list(f["stats"])
        except _READ_ERRORS as exc:
            raise _damaged(path, "the group 'stats'", exc) from exc
        for k in names:
            array_stats[k] = _data(f, f"stats/{k}", path)
    spec = None
    if _has(f, "robot_spec", path):
        spec = _json(f, "robot_spec", path)
    cloud = _data(f, "cloud", path) if _has(f, "cloud", path) else None
    try:
        prov = provenance_from_json(prov_json, robot_spec=spec, cloud=cloud, array_stats=array_stats)
    except SmapError as exc:
        raise SmapError(f"{str(path)!r} is not a valid map: {exc}") from None
    return MapParts(lower, upper, status, joints, search_lower, search_upper, searched, prov, morton, 2)


def _read_rows(f: Any, rlo: np.ndarray, rhi: np.ndarray, path: Path, *, rows: int, m: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of the chunks whose bounding box meets [rlo, rhi], each checked against its digest."""
    names = ("boxes_lower", "boxes_upper", "boxes_status")
    for k in names:
        _data(f, k, path, np.s_[:0])  # present and of a readable layout
    n = len(rlo)
    try:
        shape = f["boxes_lower"].shape
    except _READ_ERRORS as exc:
        raise _damaged(path, "dataset 'boxes_lower'", exc) from exc
    if shape != (m, n) or rows < 1:
        raise SmapError(f"{str(path)!r} is damaged: the box datasets do not have the header's {m} rows")
    clo, chi = _data(f, "index/chunk_lower", path), _data(f, "index/chunk_upper", path)
    sums = _data(f, "index/chunk_sha256", path)
    chunks = len(range(0, m, rows))
    if clo.shape != (chunks, n) or chi.shape != (chunks, n) or sums.shape != (chunks, 32):
        raise SmapError(f"{str(path)!r} is damaged: its index does not cover the {m} boxes")
    hit = np.flatnonzero(np.all((clo <= rhi) & (chi >= rlo), axis=1))
    parts_l, parts_u, parts_s = [], [], []
    # merge runs of consecutive chunks into one read each
    runs = np.split(hit, np.flatnonzero(np.diff(hit) != 1) + 1) if len(hit) else []
    for run in runs:
        a, b = int(run[0]) * rows, min(m, (int(run[-1]) + 1) * rows)
        lo = _data(f, "boxes_lower", path, np.s_[a:b])
        hi = _data(f, "boxes_upper", path, np.s_[a:b])
        st = _data(f, "boxes_status", path, np.s_[a:b])
        for c in run:
            s = slice(int(c) * rows - a, min(m, (int(c) + 1) * rows) - a)
            if digest(lo[s], hi[s], st[s]) != sums[int(c)].tobytes().hex():
                raise SmapError(f"{str(path)!r} is damaged: boxes of chunk {int(c)} do not match their SHA-256 digest")
        parts_l.append(lo)
        parts_u.append(hi)
        parts_s.append(st)
    if not parts_l:
        return np.zeros((0, n)), np.zeros((0, n)), np.zeros(0, dtype=np.uint8)
    return np.concatenate(parts_l), np.concatenate(parts_u), np.concatenate(parts_s)


# --------------------------------------------------------------------------- format 1


def _read_v1(f: Any, path: Path, rlo: np.ndarray | None, rhi: np.ndarray | None) -> MapParts:
    """A format 1 file (attributes as variable-length strings, no checksums): read as before, with a warning."""
    warnings.warn(f"{str(path)!r} is map format 1, without checksums: damage to it may go unnoticed "
                  "(load and save it again to write format 2)", UncheckedMapWarning, stacklevel=4)
    try:
        attrs = {k: f.attrs[k] for k in f.attrs}
    except _READ_ERRORS as exc:
        raise _damaged(path, "the file attributes", exc) from exc
    if "joints" not in attrs:
        raise SmapError(f"{str(path)!r} lacks the attribute 'joints' of map format v1")
    search_lower = _data(f, "search_lower", path)
    search_upper = _data(f, "search_upper", path)
    searched = _data(f, "searched", path).astype(bool)
    if rlo is None:
        lower, upper, status = (_data(f, k, path) for k in ("boxes_lower", "boxes_upper", "boxes_status"))
        if _has(f, "index", path):  # small; read so that a damaged index is found now, not by a later region read
            _data(f, "index/chunk_lower", path), _data(f, "index/chunk_upper", path)
    else:
        lower, upper, status = _read_rows_v1(f, rlo, rhi, path)
        meet = np.all((lower <= rhi) & (upper >= rlo), axis=1)
        lower, upper, status = lower[meet], upper[meet], status[meet]
    stats: dict[str, Any] = {}
    if _has(f, "stats", path):
        try:
            st = f["stats"]
            stats.update({k: (v.decode() if isinstance(v, bytes) else v) for k, v in st.attrs.items()})
            names = list(st)
        except _READ_ERRORS as exc:
            raise _damaged(path, "the group 'stats'", exc) from exc
        for k in names:
            stats[k] = _data(f, f"stats/{k}", path)
    cloud = _data(f, "cloud", path) if _has(f, "cloud", path) else None
    try:
        joints = tuple(_text(j) for j in attrs["joints"])
        keywords = dict(robot=_text(attrs.get("robot", "")), robot_digest=_text(attrs.get("robot_digest", "")),
                        criterion=_text(attrs.get("criterion", "")), epsilon=float(attrs.get("epsilon", np.nan)),
                        initial_splits=int(attrs.get("initial_splits", 0)), stats=stats, cloud=cloud,
                        created=_text(attrs.get("created", "")) or None,
                        software_version=_text(attrs.get("software_version", "")) or None,
                        singularity=_text(attrs.get("singularity", "det")), robot_spec=_read_robot_spec_v1(f))
        assert set(keywords) <= set(KEYWORDS)
        prov = Provenance.from_keywords(**keywords)
    except SmapError as exc:
        raise SmapError(f"{str(path)!r} is not a valid map: {exc}") from None
    except _READ_ERRORS as exc:
        raise _damaged(path, "the file attributes", exc) from exc
    morton = _text(attrs.get("box_order", "")) == "morton"
    return MapParts(lower, upper, status, joints, search_lower, search_upper, searched, prov, morton, 1)


def _read_rows_v1(f: Any, rlo: np.ndarray, rhi: np.ndarray, path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of the chunks whose bounding box meets [rlo, rhi] (all rows without an index)."""
    names = ("boxes_lower", "boxes_upper", "boxes_status")
    if not _has(f, "index", path):
        return tuple(_data(f, k, path) for k in names)
    for k in names:
        _data(f, k, path, np.s_[:0])
    try:
        m, n = f["boxes_lower"].shape
        rows = int(f["index"].attrs["rows_per_chunk"])
    except _READ_ERRORS as exc:
        raise _damaged(path, "the attribute 'index/rows_per_chunk'", exc) from exc
    clo, chi = _data(f, "index/chunk_lower", path), _data(f, "index/chunk_upper", path)
    hit = np.flatnonzero(np.all((clo <= rhi) & (chi >= rlo), axis=1))
    parts = [[], [], []]
    runs = np.split(hit, np.flatnonzero(np.diff(hit) != 1) + 1) if len(hit) else []
    for run in runs:
        a, b = int(run[0]) * rows, min(m, (int(run[-1]) + 1) * rows)
        for k, out in zip(names, parts):
            out.append(_data(f, k, path, np.s_[a:b]))
    if not parts[0]:
        return np.zeros((0, n)), np.zeros((0, n)), np.zeros(0, dtype=np.uint8)
    return tuple(np.concatenate(p) for p in parts)


def _read_robot_spec_v1(f: Any) -> dict[str, str] | None:
    """The embedded robot spec of a format 1 file, or None (older files have none, or it is unreadable)."""
    try:
        if "robot_spec" not in f:
            return None
        g = f["robot_spec"]
        spec = {k: _text(v) for k, v in g.attrs.items()}
        for key in g:
            spec[key] = _text(g[key][()])
    except _READ_ERRORS:  # unreadable: the map without it
        return None
    return spec
