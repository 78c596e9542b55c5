"""Checkpoints of a running computation: finished tasks streamed to disk, crash-safe.

A checkpoint is a folder beside the output map (``OUT.h5.ckpt/``):

* ``problem.h5`` -- the identity of the computation (a JSON attribute: scenario, robot,
  robot digest, software version and every search option, pruning included) and the
  pruning point cloud, so that a resumed run uses the very same cloud;
* ``part-NNNNNN.h5`` -- one *segment* per flush: the results of the tasks finished since
  the previous flush (their indices, stored boxes and statistics);
* ``units-NNNNNN.h5`` -- the open frontier: the work units (``search.search_unit``) of
  unfinished tasks finished since the previous flush, each with its stored leaves (and
  their paths) and its child units (the open boxes, with their corner determinants). A
  resumed run reopens every child unit not itself on disk, so at most the units in flight
  and the last ``every`` seconds are searched again. A unit segment whose tasks are all
  finished is deleted.

The identity includes a digest of the engine's sources (``engine_digest``): a checkpoint
made by another engine version is refused, since it might not give the same map.

Every file is written under a temporary name, flushed to disk (``fsync``) and then
renamed (``os.replace``), so a file either exists whole or not at all: a crash, a
``kill -9`` or a full disk during a write never touches what was written before (the
failed segment is deleted, its results stay buffered and are written at the next flush).
Tasks are keyed by index and are deterministic, so a task found twice is kept once.

Every dataset carries HDF5's Fletcher-32 checksum filter and every part and unit segment
the SHA-256 digest of its arrays (attribute ``sha256``; no variable-length string is
stored). A resumed run checks each segment: a damaged or truncated one is reported in one
line (a ``CheckpointDamageWarning``), deleted, and its tasks or units are computed again;
it is never merged. Boxes are stored as the map stores them (column chunks, gzip), at a
few bytes per box.

Results live in memory only between two flushes (every ``every`` seconds, or sooner once
``max_rows`` boxes are buffered); the final map is read back segment by segment.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from smap_core.errors import SmapError
from smap_core.engine.search import TaskResult, UnitResult, WorkUnit
from smap_core.maps.h5io import LIBVER, checked_dataset, digest

FORMAT = "smap-checkpoint"
FORMAT_VERSION = 3
_BOX_ROWS = 16384
"""Rows per chunk of a segment's box datasets."""
_READ_ERRORS = (OSError, RuntimeError, KeyError, ValueError, TypeError, IndexError, OverflowError, MemoryError,
                AttributeError, UnicodeDecodeError)


class CheckpointDamageWarning(RuntimeWarning):
    """A checkpoint segment failed its checks: it is deleted and its work done again."""
_LEVELS = 64
"""Columns of the per-task ``evaluated`` table (levels below the initial split)."""


def default_path(out: str | os.PathLike) -> Path:
    """The checkpoint folder beside the output map: ``OUT.h5.ckpt``."""
    out = Path(out)
    return out.with_name(out.name + ".ckpt")


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _atomic_h5(path: Path, write) -> None:
    """Write an HDF5 file with ``write(f)`` under a temporary name, fsync, rename."""
    import h5py

    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with h5py.File(tmp, "w", libver=LIBVER) as f:
            write(f)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(path.parent)


def _identity_mismatch(path: Path, mine: dict, theirs: dict) -> str | None:
    if mine.get("engine_digest") != theirs.get("engine_digest"):
        return f"checkpoint {path} was made by another engine version (engine digest {str(theirs.get('engine_digest'))[:12]}, this one {str(mine.get('engine_digest'))[:12]}): its map could differ; delete it or run without --resume"
    for key in ("scenario", "robot", "robot_digest", "software_version"):
        if mine.get(key) != theirs.get(key):
            return f"checkpoint {path} is of another computation ({key} {theirs.get(key)!r}, this run {mine.get(key)!r}): delete it or run without --resume"
    for key in sorted(set(mine) | set(theirs)):
        if mine.get(key) != theirs.get(key):
            return f"checkpoint {path} is of another computation (option {key} {theirs.get(key)!r}, this run {mine.get(key)!r}): delete it or run without --resume"
    return None


class Checkpoint:
    """A checkpoint folder: identity, cloud, and the segments of finished tasks."""

    def __init__(self, path: Path, identity: dict, cloud: np.ndarray | None, *, every: float = 60.0, max_rows: int = 2_000_000):
        self.path = Path(path)
        self.identity = identity
        self.cloud = cloud
        self.every = float(every)
        self.max_rows = int(max_rows)
        self._buffer: list[TaskResult] = []
        self._buffered: set[int] = set()
        self._buffer_rows = 0
        self._last_flush = time.monotonic()
        self._next_segment = 0
        self._units: list[UnitResult] = []
        self._unit_segments: dict[int, set[int]] = {}
        """Unit segment number -> the tasks of its units."""
        self.open_units: dict[int, list[UnitResult]] = {}
        """Task -> finished units of an unfinished task, read back on resume."""
        self.completed: dict[int, tuple[int, int]] = {}
        """Task index -> (segment number, row count) of every task on disk."""
        self.flushes = 0
        self.flush_seconds = 0.0

    # --- create / open ----------------------------------------------------------------
    @classmethod
    def create(cls, path: str | os.PathLike, identity: dict, cloud: np.ndarray | None, **kw) -> Checkpoint:
        """A fresh checkpoint (an existing one at ``path`` is removed)."""
        path = Path(path)
        if path.exists():
            ours = path.is_dir() and all(p.name == "problem.h5" or p.name.startswith(("part-", "units-", ".")) for p in path.iterdir())
            if not ours:
                raise SmapError(f"checkpoint path {path} exists and is not an smap checkpoint folder: choose another --checkpoint")
            shutil.rmtree(path)
        try:
            path.mkdir(parents=False)
        except OSError as exc:
            raise SmapError(f"cannot create checkpoint folder {path}: {exc.strerror or exc}") from None

        def write(f):
            text = json.dumps(identity, sort_keys=True)
            f.attrs["format"] = np.bytes_(FORMAT)  # fixed-size text: no variable-length string
            f.attrs["format_version"] = np.int64(FORMAT_VERSION)
            f.attrs["identity"] = np.bytes_(text.encode())
            if cloud is not None:  # the identity needs no digest: a resumed run's must equal it
                checked_dataset(f, "cloud", cloud)
                f.attrs["sha256"] = np.bytes_(digest(cloud))

        try:
            _atomic_h5(path / "problem.h5", write)
        except OSError as exc:
            raise SmapError(f"cannot write checkpoint {path}: {exc}".splitlines()[0]) from None
        return cls(path, identity, cloud, **kw)

    @classmethod
    def open(cls, path: str | os.PathLike, identity: dict, **kw) -> Checkpoint:
        """Reopen ``path`` for a resumed run; ``SmapError`` if it is of another computation."""
        import h5py

        path = Path(path)
        head = path / "problem.h5"
        if not head.is_file():
            raise SmapError(f"no checkpoint to resume at {path}")
        try:
            with h5py.File(head, "r") as f:
                version = f.attrs.get("format_version", None)
                version = int(version) if version is not None and np.size(version) == 1 else -1
                fmt = f.attrs.get("format", b"") if version == FORMAT_VERSION else b""
                if _text(fmt) != FORMAT and version == FORMAT_VERSION:
                    raise SmapError(f"{head} is not an smap checkpoint")
                if version != FORMAT_VERSION:
                    raise SmapError(f"checkpoint {path} was made by another engine version (checkpoint format {version}, this one {FORMAT_VERSION}): delete it or run without --resume")
                text = _text(f.attrs["identity"])
                cloud = f["cloud"][()] if "cloud" in f else None
                stored = _text(f.attrs.get("sha256", b""))
            theirs = json.loads(text)
            if not isinstance(theirs, dict):
                raise ValueError("the identity is not a JSON object")
        except SmapError:
            raise
        except _READ_ERRORS as exc:
            raise SmapError(f"checkpoint {head} is damaged or unreadable ({exc}); delete the checkpoint to start over".splitlines()[0]) from None
        if cloud is not None and stored != digest(cloud):
            raise SmapError(f"checkpoint {head} is damaged (its cloud's SHA-256 digest differs); delete the checkpoint to start over")
        mine = dict(identity)
        mismatch = _identity_mismatch(path, mine, theirs)
        if mismatch:
            raise SmapError(mismatch)
        ck = cls(path, theirs, cloud, **kw)
        ck._scan()
        return ck

    def _segments(self, kind: str = "part") -> list[tuple[int, Path]]:
        out = []
        for p in self.path.glob(f"{kind}-*.h5"):
            try:
                out.append((int(p.stem.split("-")[1]), p))
            except ValueError:
                continue
        return sorted(out)

    def _scan(self) -> None:
        import h5py

        for tmp in self.path.glob(".*.tmp"):  # a write cut short by a crash
            try:
                tmp.unlink()
            except OSError:
                pass
        for num, p in self._segments():
            self._next_segment = max(self._next_segment, num + 1)
            try:
                seg = _read_segment(p, _PART_KEYS)
            except _Damaged as exc:
                _discard(p, str(exc), "its tasks are computed again")
                continue
            for t, r in zip(seg["tasks"].tolist(), seg["rows"].tolist()):
                self.completed.setdefault(int(t), (num, int(r)))
        units_by_key: dict[tuple[int, ...], UnitResult] = {}
        for num, p in self._segments("units"):
            self._next_segment = max(self._next_segment, num + 1)
            try:
                units = _read_units(p)
            except _Damaged as exc:
                _discard(p, str(exc), "its units are searched again")
                continue
            self._unit_segments[num] = {u.task for u in units}
            for u in units:
                units_by_key.setdefault(u.key, u)
        for key, u in units_by_key.items():
            # a unit counts only below a chain of units on disk: a child of a lost unit would be found twice
            if u.task not in self.completed and all(key[:k] in units_by_key for k in range(1, len(key))):
                self.open_units.setdefault(u.task, []).append(u)

    # --- writing ------------------------------------------------------------------------
    def add(self, res: TaskResult) -> None:
        if res.task in self.completed or res.task in self._buffered:
            return
        self._buffered.add(res.task)
        self._buffer.append(res)
        self._buffer_rows += len(res.status)
        self.maybe_flush()

    def add_unit(self, res: UnitResult) -> None:
        """A finished work unit of an unfinished task (the open frontier's progress)."""
        self._units.append(res)
        self._buffer_rows += len(res.status)
        self.maybe_flush()

    def maybe_flush(self) -> None:
        if self._buffer_rows >= self.max_rows or time.monotonic() - self._last_flush >= self.every:
            self.flush()

    def flush(self) -> bool:
        """Write the buffered results (units, then tasks); False (with a warning) if the disk refused."""
        self._last_flush = time.monotonic()
        units = [u for u in self._units if u.task not in self.completed and u.task not in self._buffered]
        if units:
            num = self._next_segment
            try:
                _atomic_h5(self.path / f"units-{num:06d}.h5", lambda f: _write_units(f, units))
            except OSError as exc:
                warnings.warn(f"checkpoint not updated ({exc}); the previous checkpoint is intact, retrying at the next flush".splitlines()[0], RuntimeWarning, stacklevel=2)
                return False
            self._unit_segments[num] = {u.task for u in units}
            self._next_segment = num + 1
            self.flushes += 1
        self._units = []
        ok = self._flush_tasks()
        if ok:
            for num in [n for n, tasks in self._unit_segments.items() if tasks <= set(self.completed)]:
                try:
                    (self.path / f"units-{num:06d}.h5").unlink()
                except OSError:
                    pass
                del self._unit_segments[num]
        return ok

    def _flush_tasks(self) -> bool:
        buf = [r for r in self._buffer if r.task not in self.completed]
        if not buf:
            self._buffer, self._buffered, self._buffer_rows = [], set(), 0
            return True
        t0 = time.perf_counter()
        num = self._next_segment
        path = self.path / f"part-{num:06d}.h5"
        n = buf[0].lower.shape[1]

        rows = sum(len(r.status) for r in buf)
        cat = lambda xs, shape, dtype: np.concatenate(xs).astype(dtype) if rows else np.zeros(shape, dtype)  # noqa: E731
        arrays = {
            "tasks": np.array([r.task for r in buf], dtype=np.int64),
            "rows": np.array([len(r.status) for r in buf], dtype=np.int64),
            "evaluated": _evaluated(buf),
            "regular_volume": np.array([r.regular_volume for r in buf], dtype=np.float64),
            "volume": np.array([r.volume for r in buf], dtype=np.float64),
            "lower": cat([r.lower for r in buf], (0, n), np.float64),
            "upper": cat([r.upper for r in buf], (0, n), np.float64),
            "status": cat([r.status for r in buf], (0,), np.uint8),
        }

        def write(f):
            _write_segment(f, arrays)

        try:
            _atomic_h5(path, write)
        except OSError as exc:
            warnings.warn(f"checkpoint not updated ({exc}); the previous checkpoint is intact, retrying at the next flush".splitlines()[0], RuntimeWarning, stacklevel=2)
            return False
        for r in buf:
            self.completed[r.task] = (num, len(r.status))
        self._next_segment = num + 1
        self._buffer, self._buffered, self._buffer_rows = [], set(), 0
        self.flushes += 1
        self.flush_seconds += time.perf_counter() - t0
        return True

    # --- reading ------------------------------------------------------------------------
    @property
    def rows(self) -> int:
        return sum(r for _, r in self.completed.values())

    def iter_segments(self, boxes: bool = True) -> Iterator[dict]:
        """Each segment's arrays: ``tasks, rows, evaluated, regular_volume, volume`` and,
        with ``boxes``, ``lower, upper, status``. Only segments of known tasks are read, each
        checked (a segment damaged since the scan is a one-line ``SmapError``)."""

        wanted = {num for num, _ in self.completed.values()}
        for num, p in self._segments():
            if num not in wanted:
                continue
            try:
                yield _read_segment(p, _PART_KEYS, boxes=boxes)
            except _Damaged as exc:
                raise SmapError(f"checkpoint segment {p} was damaged during the run ({exc}); run again with --resume".splitlines()[0]) from None

    def remove(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)


def _evaluated(results) -> np.ndarray:
    """Boxes evaluated per level of each task or unit result, zero-padded. Shape: (len, _LEVELS)."""
    ev = np.zeros((len(results), _LEVELS), dtype=np.int64)
    for i, r in enumerate(results):
        ev[i, : len(r.evaluated)] = r.evaluated[:_LEVELS]
    return ev


def _write_units(f, units: list[UnitResult]) -> None:
    """Finished units, flattened: per unit its key, leaves and statistics; per child unit its roots."""
    _write_segment(f, _unit_arrays(units))


def _unit_arrays(units: list[UnitResult]) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}

    class _Sink:  # the arrays, by the names the segment stores them under
        def create_dataset(self, name, data):
            out[name] = np.asarray(data)

    f = _Sink()
    n = units[0].lower.shape[1]
    width = max(len(u.key) for u in units)
    keys = np.full((len(units), width), -1, dtype=np.int64)
    for i, u in enumerate(units):
        keys[i, : len(u.key)] = u.key
    f.create_dataset("key", data=keys)
    f.create_dataset("rows", data=np.array([len(u.status) for u in units], dtype=np.int64))
    f.create_dataset("evaluated", data=_evaluated(units))
    f.create_dataset("regular_volume", data=np.array([u.regular_volume for u in units]))
    cat = lambda xs, shape, dtype: np.concatenate(xs) if xs else np.zeros(shape, dtype)  # noqa: E731
    for k, shape, dtype in (("lower", (0, n), float), ("upper", (0, n), float), ("status", (0,), np.uint8), ("initial", (0,), np.int64), ("depth", (0,), np.int64), ("code", (0,), np.int64)):
        f.create_dataset(k, data=cat([getattr(u, k) for u in units], shape, dtype).astype(dtype))
    kids = [c for u in units for c in u.children]
    f.create_dataset("child_count", data=np.array([len(u.children) for u in units], dtype=np.int64))
    f.create_dataset("child_rows", data=np.array([len(c.lower) for c in kids], dtype=np.int64))
    f.create_dataset("child_depth", data=np.array([c.depth for c in kids], dtype=np.int64))
    f.create_dataset("child_has_corners", data=np.array([c.corners is not None for c in kids], dtype=bool))
    for k, shape, dtype in (("lower", (0, n), float), ("upper", (0, n), float), ("initial", (0,), np.int64), ("code", (0,), np.int64)):
        f.create_dataset(f"child_{k}", data=cat([getattr(c, k) for c in kids], shape, dtype).astype(dtype))
    with_c = [c.corners for c in kids if c.corners is not None]
    f.create_dataset("child_corners", data=cat(with_c, (0, 0), float))
    return out


def _read_units(path: Path) -> list[UnitResult]:
    """The units of a unit segment; ``_Damaged`` if it fails a check or does not add up."""
    d = _read_segment(path, _UNIT_KEYS)
    try:
        return _units_of(d)
    except _READ_ERRORS as exc:
        raise _Damaged(f"inconsistent arrays ({exc})".splitlines()[0]) from None


def _units_of(d: dict) -> list[UnitResult]:
    if int(d["rows"].sum()) != len(d["status"]) or int(d["child_count"].sum()) != len(d["child_rows"]):
        raise ValueError("row counts do not add up")
    if int(d["child_rows"].sum()) != len(d["child_lower"]):
        raise ValueError("child row counts do not add up")
    out, row, crow, cidx, corner_row = [], 0, 0, 0, 0
    for i, key in enumerate(d["key"]):
        key = tuple(int(k) for k in key if k >= 0)
        r = int(d["rows"][i])
        sl = slice(row, row + r)
        row += r
        ev = d["evaluated"][i]
        nz = np.flatnonzero(ev)
        ev = ev[: nz[-1] + 1] if nz.size else ev[:0]
        children = []
        for j in range(int(d["child_count"][i])):
            cr = int(d["child_rows"][cidx])
            csl = slice(crow, crow + cr)
            corners = None
            if d["child_has_corners"][cidx]:
                corners = d["child_corners"][corner_row : corner_row + cr]
                corner_row += cr
            children.append(WorkUnit(key[0], key + (j,), int(d["child_depth"][cidx]), d["child_lower"][csl], d["child_upper"][csl], d["child_initial"][csl], d["child_code"][csl], corners))
            crow += cr
            cidx += 1
        out.append(UnitResult(task=key[0], key=key, lower=d["lower"][sl], upper=d["upper"][sl], status=d["status"][sl], initial=d["initial"][sl],
                              depth=d["depth"][sl], code=d["code"][sl], evaluated=ev, regular_volume=float(d["regular_volume"][i]), children=children))
    return out


_PART_KEYS = ("tasks", "rows", "evaluated", "regular_volume", "volume", "lower", "upper", "status")
_UNIT_KEYS = ("key", "rows", "evaluated", "regular_volume", "lower", "upper", "status", "initial", "depth", "code",
              "child_count", "child_rows", "child_depth", "child_has_corners", "child_lower", "child_upper",
              "child_initial", "child_code", "child_corners")
_BOX_KEYS = {"lower", "upper", "child_lower", "child_upper", "child_corners"}


class _Damaged(Exception):
    """A segment that fails its checks (message: what failed)."""


def _text(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _write_segment(f, arrays: dict[str, np.ndarray]) -> None:
    """Checksummed datasets (boxes in column chunks, gzip, as in a map) and the digest of them all."""
    for name, data in arrays.items():
        if name in _BOX_KEYS and data.ndim == 2:
            checked_dataset(f, name, data, chunks=(_BOX_ROWS, 1), compression="gzip", level=4)
        else:  # integers (paths, depths, counts): the shuffle filter lets gzip see their few live bytes
            checked_dataset(f, name, data, compression="gzip", level=4, shuffle=data.dtype.kind in "iub")
    f.attrs["sha256"] = np.bytes_(digest(*arrays.values()))


def _read_segment(path: Path, keys: tuple[str, ...], *, boxes: bool = True) -> dict[str, np.ndarray]:
    """A segment's arrays, each dataset's checksum and (with ``boxes``) the segment's digest checked."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            stored = _text(f.attrs.get("sha256", b""))
            missing = [k for k in keys if k not in f]
            if missing:
                raise _Damaged(f"no dataset {missing[0]!r}")
            want = [k for k in keys if boxes or k not in _BOX_KEYS]
            d = {k: f[k][()] for k in want}
    except _Damaged:
        raise
    except _READ_ERRORS as exc:
        raise _Damaged(str(exc).splitlines()[0] if str(exc) else type(exc).__name__) from None
    if boxes and digest(*(d[k] for k in keys)) != stored:
        raise _Damaged("its SHA-256 digest differs")
    if "tasks" in d:
        if d["tasks"].shape != d["rows"].shape or len(d["evaluated"]) != len(d["tasks"]) or np.any(d["rows"] < 0):
            raise _Damaged("its per-task tables disagree")
        if boxes and (int(d["rows"].sum()) != len(d["status"]) or d["lower"].shape != d["upper"].shape
                      or len(d["lower"]) != len(d["status"])):
            raise _Damaged("its row counts do not add up")
    return d


def _discard(path: Path, why: str, then: str) -> None:
    """Report a damaged segment in one line and delete it (it is never merged)."""
    warnings.warn(f"checkpoint segment {path.name} is damaged ({why}): {then}".splitlines()[0],
                  CheckpointDamageWarning, stacklevel=4)
    try:
        path.unlink()
    except OSError:
        pass
