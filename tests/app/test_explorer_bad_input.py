"""``smap-explorer`` refuses bad input with one line and exit status 2, and never hangs."""

from __future__ import annotations

import socket
import subprocess
import sys

import h5py
import pytest

from smap_core import SmapError
from smap_core.maps.smap import synthetic_map


def explorer(*args: str) -> subprocess.CompletedProcess:
    # The timeout is the "never hangs" check: before, --port 99999 failed in viser's thread and never returned.
    return subprocess.run([sys.executable, "-m", "app", *args], capture_output=True, text=True, timeout=90)


def one_line_error(res: subprocess.CompletedProcess, *matches: str) -> None:
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr + res.stdout
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("smap-explorer: error:"), res.stderr
    for match in matches:
        assert match in lines[0], lines[0]


@pytest.mark.parametrize("port, match", [("99999", "got 99999"), ("-5", "got -5"), ("65536", "1..65535"), ("http", "integer")])
def test_port_out_of_range_is_refused_before_starting(port, match):
    one_line_error(explorer("--port", port), "--port", match)


def test_port_in_use_is_one_line():
    with socket.socket() as busy:
        busy.bind(("0.0.0.0", 0))
        busy.listen()
        port = busy.getsockname()[1]
        one_line_error(explorer("--host", "0.0.0.0", "--port", str(port)), f":{port}", "the port is in use")


def test_check_port():
    from app.server import check_port

    with pytest.raises(SmapError, match="1..65535"):
        check_port("127.0.0.1", 70000)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        with pytest.raises(OSError):
            check_port("127.0.0.1", busy.getsockname()[1])
    check_port("127.0.0.1", 0)  # the system picks a free port


def _damaged(tmp_path):
    path = tmp_path / "damaged.h5"
    synthetic_map(4, epsilon=0.1, initial_splits=4).save(path)
    with h5py.File(path, "r") as f:
        chunk = f["boxes_lower"].id.get_chunk_info(0)
    data = bytearray(path.read_bytes())
    data[chunk.byte_offset + 20 : chunk.byte_offset + 320] = bytes(300)
    path.write_bytes(bytes(data))
    return path


def test_damaged_map_is_refused_by_the_explorer(tmp_path):
    path = _damaged(tmp_path)
    one_line_error(explorer("--map", str(path), "--port", "0"), "damaged.h5", "'boxes_lower'")
    from app.logic.maps import MapEntry

    import smap_core

    with pytest.raises(SmapError, match="cannot read dataset 'boxes_lower'"):  # the map panel's "open" path
        MapEntry.open(path, smap_core.load_robot("spatial6"))
