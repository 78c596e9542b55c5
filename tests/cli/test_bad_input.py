"""Bad input to the ``smap`` command line: one line, exit status 2, nothing lost or half-written."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from smap_core import SmapError
from smap_core.maps.smap import SMap, load_map, synthetic_map
from smap_core.robot.model import PRESETS_DIR


def smap(*args: str, cwd=None, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "smap_core.cli", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)


def one_line_error(res: subprocess.CompletedProcess, *matches: str) -> str:
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("smap: error:"), res.stderr
    for match in matches:
        assert match in lines[0], lines[0]
    return lines[0]


def damaged_map(tmp_path: Path, dataset: str = "boxes_upper") -> Path:
    """A map file of the same size as a good one, with 300 bytes zeroed inside ``dataset``'s data."""
    path = tmp_path / "damaged.h5"
    synthetic_map(4, epsilon=0.1, initial_splits=4).save(path)
    with h5py.File(path, "r") as f:
        chunk = f[dataset].id.get_chunk_info(0)
    data = bytearray(path.read_bytes())
    size = len(data)
    data[chunk.byte_offset + 20 : chunk.byte_offset + 320] = bytes(300)
    path.write_bytes(bytes(data))
    assert path.stat().st_size == size
    return path


# --------------------------------------------------------------------------- map files


def test_damaged_map_is_one_line_naming_file_and_dataset(tmp_path):
    path = damaged_map(tmp_path)
    with pytest.raises(SmapError, match=r"damaged.h5' is damaged: cannot read dataset 'boxes_upper'"):
        load_map(path)
    with pytest.raises(SmapError, match=r"is damaged: cannot read dataset 'boxes_upper'"):
        SMap.read_region(path, np.zeros(4), np.ones(4))  # the chunk read by region
    one_line_error(smap("info", str(path)), "damaged.h5", "'boxes_upper'")
    one_line_error(smap("query", str(path), "--q", "0.5,0.5,0.5,0.5"), "damaged.h5", "'boxes_upper'")
    one_line_error(smap("plan", str(path), "--q0", "0.5,0.5,0.5,0.5"), "damaged.h5", "'boxes_upper'")


def test_damaged_index_is_found_at_load(tmp_path):
    path = tmp_path / "m.h5"
    synthetic_map(4, epsilon=0.1, initial_splits=4).save(path)
    with h5py.File(path, "a") as f:  # an index chunk that no longer decompresses
        del f["index/chunk_lower"]
        f["index"].create_dataset("chunk_lower", data=np.zeros((1, 4)), chunks=(1, 4), compression="gzip")
        offset = f["index/chunk_lower"].id.get_chunk_info(0).byte_offset
        size = f["index/chunk_lower"].id.get_chunk_info(0).size
    data = bytearray(path.read_bytes())
    data[offset : offset + size] = bytes(size)
    path.write_bytes(bytes(data))
    with pytest.raises(SmapError, match=r"cannot read dataset 'index/chunk_lower'"):
        load_map(path)


def test_map_missing_a_dataset_names_it(tmp_path):
    path = tmp_path / "m.h5"
    synthetic_map(3, epsilon=0.2, initial_splits=3).save(path)
    with h5py.File(path, "a") as f:
        del f["boxes_status"]
    line = one_line_error(smap("info", str(path)), "lacks the dataset 'boxes_status' of map format v1")
    assert "Unable to" not in line


def test_binary_toml_as_robot_or_scenario(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\x89HDF\r\n\x1a\n\xff\xfe" + bytes(range(256)))
    one_line_error(smap("info", str(bad)), "not a UTF-8 text file")
    one_line_error(smap("compute", str(bad), "-o", str(tmp_path / "x.h5")), "malformed scenario", "not a UTF-8")
    one_line_error(smap("compute", "--robot", str(bad), "--epsilon", "0.1", "--splits", "2", "-o", str(tmp_path / "x.h5")),
                   "malformed robot spec", "not a UTF-8")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_bad_spec_values_through_the_cli(tmp_path):
    spec = (PRESETS_DIR / "spatial6.toml").read_text()
    path = tmp_path / "r.toml"
    path.write_text(spec.replace("panda_joint3 = 0.0", 'panda_joint3 = "x"'))
    one_line_error(smap("info", str(path)), "arm.locked.panda_joint3 must be a number")
    path.write_text(spec.replace("mass = 322.0", "mass = nan"))
    one_line_error(smap("info", str(path)), "base.mass must be a finite number")


def test_region_outside_the_joint_limits_is_refused(tmp_path):
    res = smap("compute", "--robot", "spatial6", "--lower", "0,-1,-0.4,0,0.5,0", "--upper", "0.3,-0.8,0.2,0.1,0.9,0",
               "--epsilon", "0.1", "--splits", "2", "-o", str(tmp_path / "x.h5"))
    one_line_error(res, "panda_joint4", "leaves the joint limits")
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("criterion", ["ia", "tm", "cf", "pa2", "pj1"])
def test_det_criterion_on_a_redundant_arm_is_refused(tmp_path, criterion):
    res = smap("compute", "spatial7-small", "--criterion", criterion, "--workers", "1", "-o", str(tmp_path / "x.h5"))
    one_line_error(res, f"criterion '{criterion}' tests det J*", "spatial7", "rank J* < 6", "pr2")
    assert not any(tmp_path.iterdir())


def test_fewer_free_joints_than_task_coordinates_is_refused(tmp_path):
    spec = (PRESETS_DIR / "spatial6.toml").read_text()
    path = tmp_path / "five.toml"
    path.write_text(spec.replace('"panda_joint6", "panda_joint7"]', '"panda_joint6"]').replace("panda_joint3 = 0.0", "panda_joint3 = 0.0\npanda_joint7 = 0.0"))
    res = smap("compute", "--robot", str(path), "--epsilon", "0.1", "--splits", "2", "-o", str(tmp_path / "x.h5"))
    one_line_error(res, "has 5 free joints for a 6-dimensional task", "never has full rank")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["five.toml"]


# --------------------------------------------------------------------------- compute --out

SMALL = ("compute", "spatial6-small", "--workers", "1", "--quiet")


def test_out_that_is_not_a_map_is_never_overwritten(tmp_path):
    spec = tmp_path / "my_robot.toml"
    spec.write_text((PRESETS_DIR / "spatial6.toml").read_text())
    before = spec.read_bytes()
    for extra in ((), ("--force",)):
        one_line_error(smap(*SMALL, "--robot", str(spec), "-o", str(spec), *extra), "is not a smap map", "never overwritten")
        assert spec.read_bytes() == before
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.zeros(3)
    before = other.read_bytes()
    one_line_error(smap(*SMALL, "-o", str(other), "--force"), "is not a smap map")
    assert other.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my_robot.toml", "other.h5"]


def test_existing_map_is_replaced_only_with_force(tmp_path):
    out = tmp_path / "m.h5"
    synthetic_map(3, epsilon=0.2, initial_splits=3).save(out)
    before = out.read_bytes()
    one_line_error(smap(*SMALL, "-o", str(out)), "exists: pass --force to replace it")
    assert out.read_bytes() == before
    res = smap(*SMALL, "-o", str(out), "--force")
    assert res.returncode == 0, res.stderr
    assert load_map(out).robot == "spatial6"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.h5"]


@pytest.mark.parametrize("extra", [(), ("--no-checkpoint",), ("--checkpoint", "CKPT")])
def test_unwritable_output_folder_is_reported_before_computing(tmp_path, extra):
    # /proc refuses new files even to root; planar3 takes over a minute, so a quick failure came first
    extra = tuple(str(tmp_path / "ck") if e == "CKPT" else e for e in extra)
    t0 = time.monotonic()
    res = smap("compute", "planar3", "--workers", "1", "--quiet", "-o", "/proc/smap-test.h5", *extra, timeout=60)
    one_line_error(res, "cannot write in the output folder /proc")
    assert time.monotonic() - t0 < 30
    assert not any(tmp_path.iterdir())


def test_task_size_help_matches_the_default():
    from smap_core.engine.compute import MAX_TASK_SIZE, TASKS_TARGET, build_problem

    res = smap("compute", "--help")
    assert f"2^N/{TASKS_TARGET}" in " ".join(res.stdout.split()) and f"at most {MAX_TASK_SIZE}" in res.stdout
    problem, _ = build_problem("spatial6-small", initial_splits=10)
    assert problem.task_size == 2**10 // TASKS_TARGET


# --------------------------------------------------------------------------- plan options


@pytest.fixture(scope="module")
def map_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("plan") / "m.h5"
    synthetic_map(3, epsilon=0.2, initial_splits=3).save(path)
    return str(path)


@pytest.mark.parametrize(
    "args, match",
    [
        (("--beta-max", "nan"), "--beta-max must be a finite number"),
        (("--beta-min", "inf"), "--beta-min must be a finite number"),
        (("--beta-star", "0"), "--beta-star must be > 0"),
        (("--beta-star", "-0.1"), "--beta-star must be > 0"),
        (("--beta-min", "0"), "--beta-min must be > 0"),
        (("--beta-min", "0.5", "--beta-max", "0.1"), "--beta-min (0.5) must not exceed --beta-max (0.1)"),
        (("--delta", "nan"), "--delta must be a finite number"),
        (("--delta", "-1"), "--delta must be >= 0"),
        (("--max-iter", "-1"), "--max-iter must be at least 1, got -1"),
        (("--max-iter", "0"), "--max-iter must be at least 1"),
        (("--threshold", "0"), "--threshold must be > 0"),
    ],
)
def test_plan_options_are_checked_by_name(map_file, args, match):
    line = one_line_error(smap("plan", map_file, "--q0", "0.9,0.9,0.9", *args), match)
    if "--beta-max" in args[0]:
        assert "beta_min" not in line and "--beta-min" not in line


# --------------------------------------------------------------------------- warnings


def test_warning_is_one_line_printed_once(tmp_path):
    path = tmp_path / "held.h5"
    SMap([[0.1, 0.1, 0.5]], [[0.2, 0.2, 0.5]], joints=["a", "b", "c"], search_lower=[0, 0, 0.5],
         search_upper=[1, 1, 0.5], robot="synthetic").save(path)
    res = smap("query", str(path), "--q", "0.5,0.5,0.7")
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("smap: warning: q: held coordinate(s) c differ"), lines[0]
    assert "distance     exact" in res.stdout


def test_spec_typo_is_one_warning_line(tmp_path):
    path = tmp_path / "r.toml"
    path.write_text((PRESETS_DIR / "spatial6.toml").read_text().replace("mount_rpy =", "mount_rp ="))
    res = smap("info", str(path))
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("smap: warning: robot spec r.toml: unknown key base.mount_rp"), res.stderr


def test_checkpoint_every_nan_is_refused(tmp_path):
    one_line_error(smap(*SMALL, "--checkpoint-every", "nan", "-o", str(tmp_path / "x.h5")), "--checkpoint-every")
    assert not any(tmp_path.iterdir())
