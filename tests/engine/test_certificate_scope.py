"""What the certificate is about: the model's float64 parameters, and why ulps do not matter.

The proof covers ``det J*`` of the ``ChainModel`` as stored (float64 masses, CoMs,
inertias, transforms, hashed into ``robot_digest``) and the float64 constants the engine
derives from them (mass sums, ``1/m``). These tests measure how far that is from the
spec's exact numbers and what a perturbation of that size does to a certificate
(docs/conventions.md, "What is certified").
"""

from __future__ import annotations

import dataclasses
from fractions import Fraction

import numpy as np
import pytest

from smap_core.arith.taylor import TMSpace, variables
from smap_core.engine import certificates
from smap_core.engine.boxes import var_axes
from smap_core.engine.compute import CERTIFIED_FOR, compute_map
from smap_core.engine.request import MapRequest
from smap_core.robot import dynamics
from smap_core.robot.model import _subtree_links, build_model
from smap_core.robot.urdf import read_urdf

ULP = 2.0**-52
PERTURB_ULPS = 16
"""Relative perturbation of every parameter, in units of 2^-52: above the measured rounding
of the masses (about 1 ulp, below) and of the few operations behind each CoM, inertia and
transform entry (a decimal read, a cos/sin of an rpy angle, a merge of at most a dozen links)."""


def _perturbed(model, rng: np.random.Generator):
    """Every inertial and kinematic parameter times ``1 +- PERTURB_ULPS ulp`` (random signs)."""

    def p(a: np.ndarray) -> np.ndarray:
        return a * (1.0 + PERTURB_ULPS * ULP * rng.choice([-1.0, 1.0], size=a.shape))

    inertias = p(model.inertias)
    inertias = (inertias + np.swapaxes(inertias, -1, -2)) / 2
    return dataclasses.replace(model, masses=p(model.masses), coms=p(model.coms), inertias=inertias,
                               Ts_prev_joint=p(model.Ts_prev_joint), T_last_ee=p(model.T_last_ee), T_S_root=p(model.T_S_root))


def _boxes_across_the_sheet(n: int = 64, width: float = 0.004) -> tuple[np.ndarray, np.ndarray]:
    """Thin boxes of spatial6-small, side by side along panda_joint4, across the singular sheet."""
    lo0 = np.array([0.2, -1.1, -2 * np.pi / 15, 0.0, 0.6, 0.0])
    hi0 = np.array([0.4, -0.9, -0.33, 0.1, 0.8, 0.0])
    c = (lo0 + hi0) / 2
    lo, hi = np.tile(c - width / 2, (n, 1)), np.tile(c + width / 2, (n, 1))
    lo[:, 5] = hi[:, 5] = 0.0
    edges = np.linspace(lo0[2], hi0[2], n + 1)
    lo[:, 2], hi[:, 2] = edges[:-1], edges[1:]
    return lo, hi


def _det_em_bound(model, lo: np.ndarray, hi: np.ndarray):
    """Rigorous enclosure of det M_em (eq. 13) over each box: order-3 Taylor model (criterion tm)."""
    axes = var_axes(lo, hi)
    _, M_em = dynamics.inverse_chain_matrices(model, variables(TMSpace(len(axes), 3), lo, hi, var_axes=axes))
    return M_em.det().bound()


@pytest.mark.parametrize("robot", ["spatial6", "planar3"])
def test_mass_sums_are_within_an_ulp_or_two_of_exact(robot: str) -> None:
    """The total mass as the model stores it vs the exact sum (Fractions) of every part."""
    model = build_model(robot)
    urdf = read_urdf(model.urdf_path)
    links = [urdf.links[name] for name in _subtree_links(urdf, model.root_link)]
    base = model.spec["base"]
    exact = (Fraction(base["mass"]) * Fraction(base.get("scale", 1.0)) + sum(Fraction(link.mass) for link in links if link is not None)
             + sum(Fraction(p["mass"]) for p in model.spec["arm"].get("point_masses", [])))
    for total in (float(np.sum(model.masses)), float(sum(model.masses[::-1]))):  # the engine sums tip to root
        rel_ulps = abs(float((Fraction(total) - exact) / exact)) / ULP
        assert rel_ulps <= 4, f"{robot}: total mass off by {rel_ulps:.2f} ulp"
    assert rel_ulps < PERTURB_ULPS


def test_ulp_perturbations_keep_every_certificate_and_move_det_far_less_than_the_margin() -> None:
    model = build_model("spatial6")
    lo, hi = _boxes_across_the_sheet()
    free = certificates.CRITERIA["pa2"](model, lo, hi)
    bound = _det_em_bound(model, lo, hi)
    certified = (bound.lo > 0) | (bound.hi < 0)
    # the sample crosses the sheet: some boxes are not proven, most are
    assert 0 < free.sum() < len(lo) and 0 < certified.sum() < len(lo)
    margin = np.where(bound.lo > 0, bound.lo, -bound.hi)[certified].min()  # certified min |det M_em| on a box
    rng = np.random.default_rng(7)
    pts = lo + rng.random((16,) + lo.shape) * (hi - lo)
    det0 = np.linalg.det(dynamics.inverse_chain_matrices(model, pts)[1])
    for _ in range(3):
        other = _perturbed(model, rng)
        # every proof for the stored parameters is a proof for the perturbed ones too
        assert np.all(certificates.CRITERIA["pa2"](other, lo, hi)[free])
        b = _det_em_bound(other, lo, hi)
        assert np.all(((b.lo > 0) | (b.hi < 0))[certified])
        # and det moves by orders of magnitude less than the smallest certified margin
        det1 = np.linalg.det(dynamics.inverse_chain_matrices(other, pts)[1])
        change = max(np.abs(det1 - det0).max(), np.abs(b.lo - bound.lo).max(), np.abs(b.hi - bound.hi).max())
        assert change > 0, "the perturbation must change something"
        assert change * 1e5 < margin, f"det M_em moved by {change:.3g}, the smallest certified margin is {margin:.3g}"


def test_every_map_says_what_it_certifies(tmp_path) -> None:
    from smap_core.maps.smap import load_map

    request = MapRequest(robot="planar3", lower=[-0.5, -0.5, -0.3], upper=[0.5, 0.5, 0.3], epsilon=0.3,
                         initial_splits=2, search_last=True)
    smap = compute_map(request, backend="process")
    assert smap.stats["certified_for"] == CERTIFIED_FOR
    smap.save(tmp_path / "m.h5")
    assert load_map(tmp_path / "m.h5").stats["certified_for"] == CERTIFIED_FOR
    assert "float64" in CERTIFIED_FOR and "conventions.md" in CERTIFIED_FOR
