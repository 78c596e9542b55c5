"""A fuzzer for every file smap reads: map files, checkpoint segments, robot specs, scenarios.

Each mutation damages one file at random (a zeroed run, flipped bits, a truncation,
appended bytes or two swapped blocks); a reader in a worker subprocess then reads it the
way smap does, under a watchdog (a per-read timeout: the worker is killed and restarted on
a hang).  Outcomes:

* ``refused``: a one-line ``SmapError`` (for a checkpoint segment: the one-line
  ``CheckpointDamageWarning``, after which the segment is computed again, never merged);
* ``identical``: read to exactly the result of the undamaged file;
* ``hang``: the read passed the watchdog's timeout;
* ``traceback``: any other exception (or a multi-line error);
* ``wrong-but-accepted``: read without complaint to another result.

A robot spec or a scenario is hand-written text without a checksum: a changed digit is a
valid file of another robot or search, so ``wrong-but-accepted`` is expected there (a map
refuses a robot whose digest differs from its own); for the binary files it is a failure.

Used by ``tests/fuzz/test_fuzz.py`` (a few hundred mutations in CI) and
``benchmarks/bench_fuzz.py`` (10,000).
"""

from __future__ import annotations

import hashlib
import json
import os
import select
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUTCOMES = ("refused", "identical", "hang", "traceback", "wrong-but-accepted")
TEXT_KINDS = ("robot-spec", "scenario")
MUTATIONS = ("zero", "bitflip", "truncate", "append", "swap")


# --------------------------------------------------------------------------- mutations


def mutate(data: bytes, rng, kind: str | None = None) -> tuple[bytes, str]:
    """``data`` damaged once (``kind`` or a random one of ``MUTATIONS``); returns (bytes, description).

    The result always differs from ``data`` (zeros written over zeros, or two equal blocks
    swapped, are redrawn as bit flips).
    """
    kind = kind or MUTATIONS[int(rng.integers(len(MUTATIONS)))]
    out, what = _mutate(data, rng, kind)
    return (out, what) if out != data else _mutate(data, rng, "bitflip")


def _mutate(data: bytes, rng, kind: str) -> tuple[bytes, str]:
    n = len(data)
    if n == 0:
        return b"\0", "append 1"
    buf = bytearray(data)

    def length(cap: int) -> int:
        return max(1, min(cap, int(2 ** rng.uniform(0, 12))))

    if kind == "zero":
        size = length(n)
        at = int(rng.integers(0, n - size + 1))
        buf[at : at + size] = bytes(size)
        return bytes(buf), f"zero {size} at {at}"
    if kind == "bitflip":
        bits = int(rng.integers(1, 9))
        where = rng.integers(0, 8 * n, bits)
        for b in where:
            buf[int(b) // 8] ^= 1 << (int(b) % 8)
        return bytes(buf), f"flip {bits} bits near {int(where[0]) // 8}"
    if kind == "truncate":
        keep = int(rng.integers(0, n))
        return bytes(buf[:keep]), f"truncate to {keep}"
    if kind == "append":
        size = length(4096)
        extra = bytes(size) if rng.random() < 0.3 else rng.integers(0, 256, size, dtype="uint8").tobytes()
        return bytes(buf) + extra, f"append {size}"
    if kind == "swap":
        size = length(max(1, n // 2))
        a = int(rng.integers(0, n - 2 * size + 1)) if n >= 2 * size else 0
        b = int(rng.integers(a + size, n - size + 1)) if n - size >= a + size else a
        if a == b:
            return _mutate(data, rng, "bitflip")
        buf[a : a + size], buf[b : b + size] = data[b : b + size], data[a : a + size]
        return bytes(buf), f"swap {size} at {a} and {b}"
    raise ValueError(f"unknown mutation {kind!r}")


# --------------------------------------------------------------------------- the files


@dataclass(frozen=True)
class Target:
    """One file the tool reads: its kind, a name, and the undamaged bytes."""

    kind: str
    name: str
    data: bytes


def make_targets(folder: Path) -> list[Target]:
    """The undamaged inputs: a shipped map, a small map with every optional part, checkpoint
    segments (problem, part, units) of a small run, and the shipped robot specs and scenarios."""
    import numpy as np

    from smap_core.engine.compute import compute_map
    from smap_core.engine.request import MapRequest
    from smap_core.maps import h5io
    from smap_core.maps.smap import synthetic_map

    folder.mkdir(parents=True, exist_ok=True)
    targets = [Target("map", "data/spatial6.h5", (ROOT / "data/spatial6.h5").read_bytes())]
    small = synthetic_map(4, epsilon=0.08, initial_splits=4)
    rows = h5io.ROWS_PER_CHUNK
    h5io.ROWS_PER_CHUNK = 256  # several chunks, so that a region read skips some
    try:
        rng = np.random.default_rng(0)
        small = small.__class__(small.lower, small.upper, rng.integers(0, 3, len(small)).astype(np.uint8),
                                joints=small.joints, search_lower=small.search_lower, search_upper=small.search_upper,
                                robot="planar3", robot_digest="ab" * 32, criterion="pc2", epsilon=0.08,
                                initial_splits=4, cloud=rng.uniform(0, 1, (20, 4)),
                                stats={"boxes_per_level": np.arange(5), "seconds": 2.5, "workers": 2,
                                       "scenario": "small", "note": "fuzz"},
                                robot_spec={"toml": (ROOT / "assets/robots/planar3.toml").read_text(), "source": "planar3"})
        small.save(folder / "small.h5")
    finally:
        h5io.ROWS_PER_CHUNK = rows
    targets.append(Target("map", "small.h5", (folder / "small.h5").read_bytes()))
    targets += [Target("map-region", t.name, t.data) for t in targets]
    ck = folder / "run.ckpt"
    units: dict[str, bytes] = {}

    def keep_units(_boxes) -> None:  # unit segments are deleted once their tasks finish: copy one
        for p in ck.glob("units-*.h5"):
            if len(units) < 2 and p.name not in units:
                try:
                    units[p.name] = p.read_bytes()
                except OSError:
                    pass

    compute_map(MapRequest.from_scenario("planar3", epsilon=0.15, initial_splits=4, unit_budget=64), backend="process",
                checkpoint=ck, checkpoint_every=0.0, on_boxes=keep_units)
    targets.append(Target("ckpt-problem", "problem.h5", (ck / "problem.h5").read_bytes()))
    for p in sorted(ck.glob("part-*.h5"))[:2]:
        targets.append(Target("ckpt-part", p.name, p.read_bytes()))
    for name, data in sorted(units.items())[:1]:
        targets.append(Target("ckpt-units", name, data))
    shutil.copy(ck / "problem.h5", folder / "problem.h5")  # the head beside damaged segments
    for p in sorted((ROOT / "assets/robots").glob("*.toml")):
        targets.append(Target("robot-spec", p.name, p.read_bytes()))
    for p in sorted((ROOT / "assets/scenarios").glob("*.toml")):
        targets.append(Target("scenario", p.name, p.read_bytes()))
    return targets


# --------------------------------------------------------------------------- the worker side


def _digest(*parts) -> str:
    import numpy as np

    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(f"{p.dtype.str}{p.shape}".encode())
            h.update(np.ascontiguousarray(p).tobytes())
        else:
            h.update(json.dumps(p, sort_keys=True, default=str).encode())
        h.update(b";")
    return h.hexdigest()


def _map_result(smap) -> str:
    import numpy as np

    prov = smap.provenance
    arrays = {k: np.asarray(v) for k, v in prov.stats.items() if np.ndim(v) > 0}
    return _digest(smap.lower, smap.upper, smap.status, smap.search_lower, smap.search_upper, smap.searched,
                   list(smap.joints), prov.to_json(), prov.robot_spec, *(arrays[k] for k in sorted(arrays)),
                   sorted(arrays), prov.cloud if prov.cloud is not None else "no cloud")


def _checkpoint_result(folder: Path, identity: dict) -> tuple[str, bool]:
    """(result digest, damage reported) of opening a checkpoint folder and reading it all."""
    import warnings

    from smap_core.engine.checkpoint import Checkpoint, CheckpointDamageWarning

    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        ck = Checkpoint.open(folder, identity)
        parts = []
        for seg in ck.iter_segments(boxes=True):
            parts += [seg[k] for k in sorted(seg)]
    damaged = [w for w in rec if issubclass(w.category, CheckpointDamageWarning)]
    if any("\n" in str(w.message) for w in damaged):
        raise RuntimeError("a damage warning of several lines")
    units = []
    for t in sorted(ck.open_units):
        for u in sorted(ck.open_units[t], key=lambda u: u.key):
            units += [list(u.key), u.lower, u.upper, u.status, u.initial, u.depth, u.code, u.evaluated,
                      u.regular_volume, [(c.key, c.depth) for c in u.children]]
            units += [a for c in u.children for a in (c.lower, c.upper, c.initial, c.code,
                                                       c.corners if c.corners is not None else "none")]
    return _digest(sorted(ck.completed.items()), ck.identity, ck.cloud if ck.cloud is not None else "none",
                   *parts, *units), bool(damaged)


def read_one(kind: str, path: Path, aux: Path) -> tuple[str, str]:
    """Read ``path`` as smap reads a file of ``kind``: ("ok", result digest) or ("refused", message).

    Any exception other than ``SmapError`` propagates (the caller counts it a traceback).
    """
    import numpy as np

    from smap_core.errors import SmapError

    try:
        if kind == "map":
            from smap_core.maps.smap import load_map

            return "ok", _map_result(load_map(path))
        if kind == "map-region":
            import h5py  # noqa: F401 - the region is the lower half of the undamaged search box

            from smap_core.maps.smap import SMap

            lo, hi = np.load(aux / f"{path.name.split('.')[0]}-region.npy")
            return "ok", _map_result(SMap.read_region(path, lo, hi))
        if kind.startswith("ckpt-"):
            folder = path.parent
            identity = json.loads((aux / "identity.json").read_text())
            digest, damaged = _checkpoint_result(folder, identity)
            return ("refused", "damage reported") if damaged else ("ok", digest)
        if kind == "robot-spec":
            import warnings

            from smap_core.robot.robot import load_robot

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # an unknown key is one warning line; the result decides
                robot = load_robot(str(path))
            return "ok", _digest(robot.digest)
        if kind == "scenario":
            import warnings

            from smap_core.engine.scenario import load_scenario

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                s = load_scenario(str(path))
            return "ok", _digest(s.name, s.robot, s.lower, s.upper, s.epsilon, s.initial_splits, s.search_last,
                                 s.attempt_width)
    except SmapError as exc:
        text = str(exc)
        if "\n" in text.strip():
            raise RuntimeError(f"a SmapError of several lines: {text[:200]!r}") from None
        return "refused", text
    raise ValueError(f"unknown kind {kind!r}")


def worker_main() -> None:
    """The worker loop: one JSON request per line on stdin, one JSON answer per line on stdout."""
    import traceback
    import warnings

    warnings.simplefilter("ignore")  # the outcome is what counts; a format 1 warning or the like is not one
    out = sys.stdout
    sys.stdout = sys.stderr  # nothing else may write into the answers
    for line in sys.stdin:
        req = json.loads(line)
        try:
            status, detail = read_one(req["kind"], Path(req["path"]), Path(req["aux"]))
        except BaseException as exc:  # noqa: BLE001 - everything that is not a SmapError is a finding
            status = "traceback"
            detail = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''} | " + \
                     traceback.format_exc().strip().splitlines()[-3][:200]
        out.write(json.dumps({"status": status, "detail": detail}) + "\n")
        out.flush()


# --------------------------------------------------------------------------- the parent side


class Worker:
    """A reader subprocess with a per-read watchdog (killed and restarted on a hang)."""

    def __init__(self, timeout: float) -> None:
        self.timeout = timeout
        self.proc: subprocess.Popen | None = None

    def _start(self) -> None:
        code = "import sys; sys.path.insert(0, sys.argv[1]); import fuzzing; fuzzing.worker_main()"
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
        self.proc = subprocess.Popen([sys.executable, "-c", code, str(Path(__file__).parent)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)

    def read(self, kind: str, path: Path, aux: Path, timeout: float | None = None) -> dict:
        if self.proc is None or self.proc.poll() is not None:
            self._start()
        assert self.proc and self.proc.stdin and self.proc.stdout
        self.proc.stdin.write(json.dumps({"kind": kind, "path": str(path), "aux": str(aux)}) + "\n")
        self.proc.stdin.flush()
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout or self.timeout)
        line = self.proc.stdout.readline() if ready else ""
        if not line:
            crashed = bool(ready)  # the worker died (a crash in libhdf5, say) rather than hung
            self.close()
            return {"status": "traceback" if crashed else "hang", "detail": "the reader process died" if crashed else "watchdog"}
        return json.loads(line)

    def close(self) -> None:
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.proc = None


@dataclass
class Report:
    counts: Counter
    """(kind, outcome) -> mutations."""
    findings: list[tuple[str, str, str, str, str]]
    """(kind, file, mutation, outcome, detail) of every hang, traceback and binary wrong-but-accepted."""
    seconds: float

    def table(self) -> str:
        kinds = sorted({k for k, _ in self.counts})
        lines = [f"{'file kind':<14}" + "".join(f"{o:>20}" for o in OUTCOMES) + f"{'total':>8}"]
        for k in kinds:
            row = [self.counts[(k, o)] for o in OUTCOMES]
            lines.append(f"{k:<14}" + "".join(f"{v:>20}" for v in row) + f"{sum(row):>8}")
        tot = [sum(self.counts[(k, o)] for k in kinds) for o in OUTCOMES]
        lines.append(f"{'all':<14}" + "".join(f"{v:>20}" for v in tot) + f"{sum(tot):>8}")
        return "\n".join(lines)


def run(count: int, seed: int = 0, *, timeout: float = 5.0, folder: Path | None = None,
        progress=None) -> Report:
    """``count`` mutations, spread evenly over the file kinds and each kind's files (``make_targets``),
    read under the watchdog."""
    import numpy as np

    own = folder is None
    folder = Path(tempfile.mkdtemp(prefix="smap-fuzz-")) if own else folder
    t0 = time.perf_counter()
    worker = Worker(timeout)
    try:
        aux = folder / "aux"
        targets = make_targets(aux)
        import h5py

        with h5py.File(aux / "problem.h5", "r") as f:
            raw = f.attrs["identity"]
        (aux / "identity.json").write_text(raw.decode() if isinstance(raw, bytes) else str(raw))
        for t in targets:
            if t.kind == "map-region":
                with h5py.File(aux / t.name if (aux / t.name).exists() else ROOT / t.name, "r") as f:
                    lo, hi = f["search_lower"][()], f["search_upper"][()]
                np.save(aux / f"{Path(t.name).name.split('.')[0]}-region.npy", np.stack([lo, 0.5 * (lo + hi)]))
        reference: dict[tuple[str, str], str] = {}
        for t in targets:
            path = _place(folder / "ref", t, t.data, aux)
            got = worker.read(t.kind, path, aux, timeout=120.0)  # the first read imports and compiles
            if got["status"] != "ok":
                raise RuntimeError(f"the undamaged {t.kind} {t.name} does not read: {got}")
            reference[(t.kind, t.name)] = got["detail"]
        rng = np.random.default_rng(seed)
        counts: Counter = Counter()
        findings = []
        kinds = sorted({t.kind for t in targets})
        by_kind = {k: [t for t in targets if t.kind == k] for k in kinds}
        for i in range(count):  # the kinds in turn, and each kind's files in turn
            files = by_kind[kinds[i % len(kinds)]]
            t = files[(i // len(kinds)) % len(files)]
            data, what = mutate(t.data, rng)
            path = _place(folder / "case", t, data, aux)
            got = worker.read(t.kind, path, aux)
            if got["status"] == "refused":
                outcome = "refused"
            elif got["status"] == "ok":
                outcome = "identical" if got["detail"] == reference[(t.kind, t.name)] else "wrong-but-accepted"
            else:
                outcome = got["status"]
            counts[(t.kind, outcome)] += 1
            if outcome in ("hang", "traceback") or (outcome == "wrong-but-accepted" and t.kind not in TEXT_KINDS):
                findings.append((t.kind, t.name, what, outcome, str(got.get("detail", ""))[:300]))
            if progress is not None and (i + 1) % 500 == 0:
                progress(i + 1, counts)
        return Report(counts, findings, time.perf_counter() - t0)
    finally:
        worker.close()
        if own:
            shutil.rmtree(folder, ignore_errors=True)


def _place(where: Path, t: Target, data: bytes, aux: Path) -> Path:
    """Write ``data`` where the reader of ``t.kind`` finds it (a checkpoint segment beside its head)."""
    if where.exists():
        shutil.rmtree(where)
    where.mkdir(parents=True)
    name = Path(t.name).name
    if t.kind in ("ckpt-part", "ckpt-units"):
        shutil.copy(aux / "problem.h5", where / "problem.h5")
    if t.kind == "ckpt-problem":
        name = "problem.h5"
    if t.kind == "robot-spec":  # a fresh name: the robot loader caches by path and time
        name = f"{Path(name).stem}-{time.monotonic_ns()}.toml"
    path = where / name
    path.write_bytes(data)
    return path
