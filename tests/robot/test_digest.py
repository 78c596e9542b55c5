"""The robot digest is the same on every machine: float64 noise in the last bits (another
libm's ``sin``/``cos``, another BLAS's products, an exact 0 computed as 1e-17) leaves it
unchanged, while a change of the robot a user could make changes it."""

from __future__ import annotations

import numpy as np
import pytest

import smap_core
from smap_core.robot.model import description_digest


def _description(model) -> dict:
    """The description the digest hashes, rebuilt from the model's fields."""
    return {
        "name": model.name, "motion": model.motion, "joint_names": list(model.joint_names), "locked": dict(model.locked),
        "lower": model.lower.tolist(), "upper": model.upper.tolist(), "masses": model.masses.tolist(),
        "coms": model.coms.tolist(), "inertias": model.inertias.tolist(), "Ts_prev_joint": model.Ts_prev_joint.tolist(),
        "axes": model.axes.tolist(), "T_last_ee": model.T_last_ee.tolist(),
    }


def _noisy(x: np.ndarray, rng: np.random.Generator, ulps: int = 8) -> np.ndarray:
    """``x`` moved by up to ``ulps`` ulps, and its zeros by up to 1e-16 either way."""
    out = x.copy()
    flat = out.reshape(-1)
    for i in range(flat.size):
        for _ in range(int(rng.integers(0, ulps + 1))):
            flat[i] = np.nextafter(flat[i], np.inf if rng.random() < 0.5 else -np.inf)
        if x.reshape(-1)[i] == 0.0:
            flat[i] = rng.uniform(-1e-16, 1e-16)
    return out


@pytest.mark.parametrize("name", ["planar3", "spatial6", "spatial7"])
def test_digest_ignores_last_bit_noise_and_sees_a_change(name):
    model = smap_core.load_robot(name).model
    d = _description(model)
    assert description_digest(d) == model.digest  # the rebuilt description is the hashed one
    rng = np.random.default_rng(3)
    keys = ("lower", "upper", "masses", "coms", "inertias", "Ts_prev_joint", "axes", "T_last_ee")
    for _ in range(5):
        noisy = dict(d, **{k: _noisy(np.asarray(d[k], dtype=float), rng).tolist() for k in keys})
        assert description_digest(noisy) == model.digest
    heavier = dict(d, masses=(np.asarray(d["masses"]) * (1 + 1e-6)).tolist())
    assert description_digest(heavier) != model.digest
    longer = np.asarray(d["Ts_prev_joint"]).copy()
    longer[1, 0, 3] += 1e-6
    assert description_digest(dict(d, Ts_prev_joint=longer.tolist())) != model.digest


def test_a_map_names_its_robot_by_either_digest():
    robot = smap_core.load_robot("spatial6")
    assert robot.matches_digest(robot.digest) and robot.matches_digest(robot.model.exact_digest)
    assert not robot.matches_digest(smap_core.load_robot("spatial7").digest)
    for f in ("spatial6.h5", "spatial6-full.h5"):
        assert robot.matches_digest(smap_core.load_map(smap_core.resources.shipped("data") / f).robot_digest), f
