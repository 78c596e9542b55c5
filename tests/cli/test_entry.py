"""The ``smap`` program's entry (``smap_core.cli.entry``): it ends the process without the
interpreter's teardown, and nothing of a command's output, file or exit status is lost."""

from __future__ import annotations

import subprocess
import sys

from smap_core.maps.smap import load_map
from smap_core.resources import shipped


def _smap(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "smap_core.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def test_output_and_status_survive_the_fast_exit(tmp_path):
    p = _smap("info", str(shipped("data") / "planar3.h5"))
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert any(line.startswith("map") for line in lines)
    assert lines[-1].startswith("file") and "format 2" in lines[-1]  # the last line too: the streams were flushed

    bad = _smap("info", str(tmp_path / "missing.h5"))
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and bad.stderr.startswith("smap: error:")

    help_ = _smap("--version")
    assert help_.returncode == 0 and help_.stdout.startswith("smap ")


def test_a_compute_writes_its_whole_map_before_the_fast_exit(tmp_path):
    out = tmp_path / "tiny.h5"
    p = _smap("compute", "planar3", "--splits", "2", "--epsilon", "0.2", "--workers", "2", "-q", "--out", str(out), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith(f"wrote {out}")
    smap = load_map(out)  # checksummed: a file cut short would not load
    assert len(smap) > 0 and f"{len(smap):,} boxes" in p.stdout
    assert not (tmp_path / "tiny.h5.ckpt").exists() and not any(tmp_path.glob(".*.tmp"))  # the checkpoint removed
