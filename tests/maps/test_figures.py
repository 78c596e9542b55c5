"""The paper's figures: files are written, labelled, and bad requests are one-line errors."""

from __future__ import annotations

import numpy as np
import pytest

from smap_core.maps import figures
from smap_core.cli import main
from smap_core.errors import SmapError
from smap_core.maps.planner import plan
from smap_core.maps.smap import SMap, synthetic_map


@pytest.fixture(scope="module")
def map_path(tmp_path_factory):
    base = synthetic_map(4, epsilon=0.13)
    smap = SMap(base.lower, base.upper, np.arange(len(base)) % 3, joints=[f"panda_joint{i}" for i in (1, 2, 4, 5)],
                search_lower=base.search_lower, search_upper=base.search_upper, robot="synthetic")
    path = tmp_path_factory.mktemp("fig") / "m.h5"
    smap.save(path)
    return path, smap


def test_projection_and_slices(map_path, tmp_path) -> None:
    _, smap = map_path
    fig = figures.projection_figure(smap, 0, 2)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "panda_joint1 [rad]" and ax.get_ylabel() == "panda_joint4 [rad]"
    assert sum(len(c.get_paths()) for c in ax.collections) > 0
    paths = figures.save_figure(fig, [tmp_path / "f2.png", tmp_path / "f2.svg"])
    assert all((tmp_path / p).stat().st_size > 1000 for p in paths)
    assert (tmp_path / "f2.png").read_bytes()[:4] == b"\x89PNG"
    assert b"<svg" in (tmp_path / "f2.svg").read_bytes()[:500]
    fig = figures.slices_figure(smap, 0, 1, [{2: 0.5, 3: 0.5}, {2: 0.2, 3: 0.7}], half_thickness=0.03)
    # each panel draws exactly the boxes meeting its slab
    for ax, at in zip(fig.axes, ({2: 0.5, 3: 0.5}, {2: 0.2, 3: 0.7})):
        want = np.all([(smap.lower[:, j] <= v + 0.03) & (smap.upper[:, j] >= v - 0.03) for j, v in at.items()],
                      axis=0)
        rects = {(int(s), *r) for s, r in zip(smap.status[want], np.stack(
            [smap.lower[want, 0], smap.lower[want, 1], smap.upper[want, 0], smap.upper[want, 1]], axis=1).tolist())}
        drawn = sum(len(c.get_paths()) for c in ax.collections)
        assert drawn == len(rects) > 0  # one rectangle per distinct (status, projection)
    figures.save_figure(fig, [tmp_path / "f3.png"])
    with pytest.raises(SmapError, match="different"):
        figures.projection_figure(smap, 1, 1)
    with pytest.raises(SmapError, match="png or .svg"):
        figures.save_figure(figures.projection_figure(smap), [tmp_path / "f.jpg"])


def test_plan_figure(map_path, tmp_path) -> None:
    _, smap = map_path
    res = plan(smap, None, np.array([0.9, 0.5, 0.5, 0.5]), cost="joint:1")
    fig = figures.plan_figure(smap, res, None, x=0, y=1)
    assert fig.axes[2].get_ylabel().startswith("distance") and fig.axes[1].get_ylabel() == "det J*"
    figures.save_figure(fig, [tmp_path / "f4.svg"])
    assert (tmp_path / "f4.svg").stat().st_size > 1000


def test_cli_figures(map_path, tmp_path, capsys) -> None:
    path, _ = map_path
    assert main(["figure", "fig2", str(path), "--x", "1", "--y", "3", "--out", str(tmp_path / "a.png")]) == 0
    assert main(["figure", "fig3", str(path), "--at", "3=0.5,4=0.5", "--at", "3=0.3,4=0.5",
                 "--out", str(tmp_path / "b.svg")]) == 0
    assert main(["figure", "fig4", str(path), "--q0", "0.9,0.5,0.5,0.5", "--cost", "joint:1",
                 "--out", str(tmp_path / "c.png")]) == 0
    for name in ("a.png", "b.svg", "c.png"):
        assert (tmp_path / name).stat().st_size > 1000
    capsys.readouterr()
    assert main(["figure", "fig3", str(path), "--out", str(tmp_path / "d.png")]) == 2
    assert main(["figure", "fig3", str(path), "--at", "1=0.5", "--out", str(tmp_path / "d.png")]) == 2
    assert main(["figure", "fig2", str(path), "--x", "9", "--out", str(tmp_path / "d.png")]) == 2
    assert main(["figure", "fig2", str(path), "--out", str(tmp_path / "no" / "d.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("smap: error:") == 4 and "Traceback" not in err
