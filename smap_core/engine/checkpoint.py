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

FORMAT = "smap-checkpoint"
FORMAT_VERSION = 2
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
        with h5py.File(tmp, "w") as f:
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
            f.attrs["format"] = FORMAT
            f.attrs["format_version"] = np.int64(FORMAT_VERSION)
            f.attrs["identity"] = json.dumps(identity, sort_keys=True)
            if cloud is not None:
                f.create_dataset("cloud", data=cloud)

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
                if f.attrs.get("format") != FORMAT:
                    raise SmapError(f"{head} is not an smap checkpoint")
                if int(f.attrs.get("format_version", -1)) != FORMAT_VERSION:
                    raise SmapError(f"checkpoint {path} was made by another engine version (checkpoint format {int(f.attrs.get('format_version', -1))}, this one {FORMAT_VERSION}): delete it or run without --resume")
                theirs = json.loads(f.attrs["identity"])
                cloud = f["cloud"][()] if "cloud" in f else None
        except OSError as exc:
            raise SmapError(f"cannot read checkpoint {head}: {exc}".splitlines()[0]) from None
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
            try:
                with h5py.File(p, "r") as f:
                    tasks, rows = f["tasks"][()], f["rows"][()]
            except OSError as exc:
                raise SmapError(f"checkpoint segment {p} is unreadable ({exc}); delete the checkpoint to start over".splitlines()[0]) from None
            for t, r in zip(tasks.tolist(), rows.tolist()):
                self.completed.setdefault(int(t), (num, int(r)))
            self._next_segment = max(self._next_segment, num + 1)
        for num, p in self._segments("units"):
            try:
                units = _read_units(p)
            except (OSError, KeyError) as exc:
                raise SmapError(f"checkpoint segment {p} is unreadable ({exc}); delete the checkpoint to start over".splitlines()[0]) from None
            self._unit_segments[num] = {u.task for u in units}
            self._next_segment = max(self._next_segment, num + 1)
            for u in units:
                if u.task not in self.completed:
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

        def write(f):
            f.create_dataset("tasks", data=np.array([r.task for r in buf], dtype=np.int64))
            f.create_dataset("rows", data=np.array([len(r.status) for r in buf], dtype=np.int64))
            f.create_dataset("evaluated", data=_evaluated(buf))
            f.create_dataset("regular_volume", data=np.array([r.regular_volume for r in buf]))
            f.create_dataset("volume", data=np.array([r.volume for r in buf]))
            rows = sum(len(r.status) for r in buf)
            opts = dict(compression="lzf") if rows else {}
            f.create_dataset("lower", data=np.concatenate([r.lower for r in buf]) if rows else np.zeros((0, n)), **opts)
            f.create_dataset("upper", data=np.concatenate([r.upper for r in buf]) if rows else np.zeros((0, n)), **opts)
            f.create_dataset("status", data=np.concatenate([r.status for r in buf]).astype(np.uint8) if rows else np.zeros(0, np.uint8), **opts)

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
        with ``boxes``, ``lower, upper, status``. Only segments of known tasks are read."""
        import h5py

        wanted = {num for num, _ in self.completed.values()}
        for num, p in self._segments():
            if num not in wanted:
                continue
            with h5py.File(p, "r") as f:
                yield {k: f[k][()] for k in f if boxes or k not in ("lower", "upper", "status")}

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


def _read_units(path: Path) -> list[UnitResult]:
    import h5py

    with h5py.File(path, "r") as f:
        d = {k: f[k][()] for k in f}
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
