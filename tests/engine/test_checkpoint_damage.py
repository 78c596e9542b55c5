"""Damaged checkpoint segments: detected by their checksums, reported in one line, computed
again on resume and never merged; the checkpoint's size per stored box."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import assert_same_map

from smap_core.engine.checkpoint import Checkpoint, CheckpointDamageWarning, default_path
from smap_core.engine.compute import compute_map
from smap_core.engine.request import MapRequest
from smap_core.errors import SmapError
from smap_core.maps.smap import load_map

REQUEST = MapRequest.from_scenario("spatial6-small", epsilon=0.05)


@pytest.fixture(scope="module")
def reference():
    return compute_map(REQUEST, backend="process")


def _parts(ck: Path) -> list[Path]:
    return sorted(ck.glob("part-*.h5"))


def _flip(path: Path, dataset: str, count: int = 4) -> None:
    """Change ``count`` bytes in the middle of the first chunk of ``dataset`` (the file keeps its size)."""
    with h5py.File(path, "r") as f:
        info = f[dataset].id.get_chunk_info(0)
    data = bytearray(path.read_bytes())
    at = info.byte_offset + info.size // 2
    for i in range(at, at + count):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


def _stopped_run(tmp_path: Path) -> tuple[Path, Path]:
    """A checkpoint as a stopped run leaves it: several parts on disk, the last ones missing."""
    out = tmp_path / "m.h5"
    ck = default_path(out)
    compute_map(REQUEST, backend="process", checkpoint=ck, checkpoint_every=0.0)
    parts = _parts(ck)
    assert len(parts) >= 4, "too few parts to damage some and lose others"
    parts[-1].unlink()  # the run stopped before its last flush
    return out, ck


def test_damaged_rows_and_boxes_are_recomputed_not_merged(tmp_path, reference):
    out, ck = _stopped_run(tmp_path)
    parts = _parts(ck)
    _flip(parts[1], "rows")
    _flip(parts[2], "lower")
    with pytest.warns(CheckpointDamageWarning) as rec:
        again = compute_map(REQUEST, backend="process", checkpoint=ck, resume=True)
    lines = [str(w.message) for w in rec if issubclass(w.category, CheckpointDamageWarning)]
    assert len(lines) == 2 and all("\n" not in line for line in lines), lines
    assert parts[1].name in lines[0] and "computed again" in lines[0]
    assert parts[2].name in lines[1]
    assert_same_map(again, reference)
    reopened = Checkpoint.open(ck, REQUEST.prepare().identity())
    assert sorted(reopened.completed) == list(range(REQUEST.prepare().problem.n_tasks))


def test_a_truncated_part_and_a_small_change_to_a_bound_are_found(tmp_path, reference):
    out, ck = _stopped_run(tmp_path)
    parts = _parts(ck)
    data = parts[0].read_bytes()
    parts[0].write_bytes(data[: len(data) // 2])
    _flip(parts[1], "upper", count=1)  # one byte: a box bound changed by a little, still lower <= upper
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        again = compute_map(REQUEST, backend="process", checkpoint=ck, resume=True)
    names = sorted(str(w.message).split()[2] for w in rec if issubclass(w.category, CheckpointDamageWarning))
    assert names == sorted([parts[0].name, parts[1].name])
    assert_same_map(again, reference)


def test_kill_9_damage_then_cli_resume_says_which_parts_in_one_line(tmp_path, reference):
    """The real thing: a CLI run killed mid-way, 4 bytes of one part's rows and of another's
    lower boxes changed, ``--resume``: one warning line per damaged part, the uninterrupted map."""
    out = tmp_path / "m.h5"
    ck = default_path(out)
    code = "import sys; from smap_core.cli import main; sys.exit(main(sys.argv[1:]))"
    args = [sys.executable, "-c", code, "compute", "spatial6-small", "--epsilon", "0.05"]
    proc = subprocess.Popen([*args, "--workers", "2", "--checkpoint-every", "0.01", "-q", "-o", str(out)], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(_parts(ck)) < 2 and proc.poll() is None:
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be killed: " + proc.communicate()[1]
    os.killpg(proc.pid, signal.SIGKILL)  # the CLI and its pool workers
    proc.wait()
    parts = _parts(ck)
    _flip(parts[0], "rows")
    _flip(parts[1], "lower")
    resumed = subprocess.run([*args, "--workers", "1", "--resume", "-q", "-o", str(out)], cwd=tmp_path,
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    lines = [line for line in resumed.stderr.splitlines() if "damaged" in line]
    assert len(lines) == 2, resumed.stderr
    assert parts[0].name in lines[0] and parts[1].name in lines[1], lines
    assert all(line.startswith("smap: warning: checkpoint segment") and "computed again" in line for line in lines)
    assert "Traceback" not in resumed.stderr
    assert_same_map(load_map(out), reference)


def test_damaged_head_is_one_line(tmp_path):
    ck = tmp_path / "c.ckpt"
    compute_map(REQUEST, backend="process", checkpoint=ck)
    head = ck / "problem.h5"
    data = head.read_bytes()
    head.write_bytes(data[:100])
    with pytest.raises(SmapError, match="problem.h5 is damaged or unreadable") as exc:
        compute_map(REQUEST, backend="process", checkpoint=ck, resume=True)
    assert "\n" not in str(exc.value)


def test_checkpoint_is_within_a_few_times_the_map(tmp_path):
    out = tmp_path / "m.h5"
    ck = default_path(out)
    smap = compute_map(REQUEST, backend="process", checkpoint=ck, checkpoint_every=1e9)
    smap.save(out)
    ck_bytes = sum(p.stat().st_size for p in _parts(ck))
    map_bytes = out.stat().st_size
    assert ck_bytes <= 4 * map_bytes, f"checkpoint {ck_bytes / len(smap):.1f} B/box, map {map_bytes / len(smap):.1f} B/box"
    assert np.isfinite(ck_bytes / len(smap))


def test_a_lost_unit_segment_reopens_its_units_not_their_children(tmp_path):
    """A snapshot of a run with open units; one unit segment damaged: the resumed map is the same."""
    import shutil

    request = MapRequest.from_scenario("planar3", epsilon=0.15, initial_splits=4, unit_budget=64)
    reference = compute_map(request, backend="process")
    ck = tmp_path / "run.ckpt"
    snap = tmp_path / "snap.ckpt"

    def snapshot(_boxes) -> None:  # the first moment with several unit segments on disk
        if not snap.exists() and len(list(ck.glob("units-*.h5"))) >= 3:
            shutil.copytree(ck, snap, ignore=shutil.ignore_patterns(".*"))

    compute_map(request, backend="process", checkpoint=ck, checkpoint_every=0.0, on_boxes=snapshot)
    assert snap.exists(), "no moment with three unit segments: the test proves nothing"
    units = sorted(snap.glob("units-*.h5"))
    _flip(units[0], "key")  # the earliest: its units are ancestors of later ones
    with pytest.warns(CheckpointDamageWarning, match=units[0].name):
        again = compute_map(request, backend="process", checkpoint=snap, resume=True)
    assert_same_map(again, reference)
