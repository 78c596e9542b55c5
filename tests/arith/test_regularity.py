"""Tests of smap_core.arith.regularity: regularity proofs must never be wrong.

Checks: a matrix declared regular has vertex determinants of one sign (exact rational
arithmetic where the float determinant is not clearly nonzero) and random members with
nonzero determinants of that sign; every interval matrix that contains an exactly
singular matrix is *not* declared regular; the inverse enclosure contains the exact
inverses (arb balls) of random members and vertices; the spectral-radius bound is an
upper bound (numpy / mpmath eigenvalues) and close to tight on positive matrices.
"""

from __future__ import annotations

import itertools
from collections import Counter
from fractions import Fraction

import flint
import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smap_core.arith import regularity as reg
from smap_core.arith.interval import Interval
from conftest import write_case_report

flint.ctx.prec = 200
CASES: Counter[str] = Counter()


@pytest.fixture(scope="module", autouse=True)
def _report_case_counts():
    yield
    write_case_report("regularity", CASES)


def _det_exact(M: np.ndarray) -> Fraction:
    """Exact determinant of a small float matrix (Laplace expansion in rationals)."""
    F = [[Fraction(v) for v in row] for row in M.tolist()]
    n = len(F)
    if n == 1:
        return F[0][0]
    if n == 2:
        return F[0][0] * F[1][1] - F[0][1] * F[1][0]
    total = Fraction(0)
    for j in range(n):
        minor = np.delete(np.delete(M, 0, axis=0), j, axis=1)
        total += (-1) ** j * F[0][j] * _det_exact(minor)
    return total


def _det_signs(Ms: np.ndarray) -> np.ndarray:
    """Signs of det for a stack of small float matrices: float where clear, exact otherwise."""
    d = np.linalg.det(Ms)
    scale = np.prod(np.linalg.norm(Ms, axis=-1), axis=-1)  # Hadamard bound
    signs = np.sign(d)
    unclear = np.abs(d) <= 1e-8 * scale
    for i in np.flatnonzero(unclear):
        e = _det_exact(Ms[i])
        signs[i] = (e > 0) - (e < 0)
    return signs


def _vertices(A: Interval) -> np.ndarray:
    n = A.shape[-1]
    choice = np.array(list(itertools.product([0, 1], repeat=n * n)), dtype=bool).reshape(-1, n, n)
    return np.where(choice[:, None], A.hi, A.lo)


def _random_interval_matrices(rng: np.random.Generator, batch: int, n: int, kind: str) -> Interval:
    M = rng.standard_normal((batch, n, n))
    if kind == "near_singular":
        U, s, Vt = np.linalg.svd(M)
        s[:, -1] = 10.0 ** rng.uniform(-12, -2, batch)
        M = U @ (s[..., None] * Vt)
    r = np.abs(rng.standard_normal((batch, n, n))) * 10.0 ** rng.uniform(-10, 0, (batch, 1, 1))
    if kind == "boundary":
        # radii around the distance to singularity: decisions right at the threshold
        smin = np.linalg.svd(M, compute_uv=False)[:, -1]
        r = np.ones((batch, n, n)) * (smin / n * rng.uniform(0.2, 3.0, batch))[:, None, None]
    if kind == "degenerate":
        r = np.zeros_like(r)
    lo = M - r * rng.random((batch, n, n))
    hi = M + r * rng.random((batch, n, n))
    return Interval(lo, hi)


def _regularity_body(seed: int, n: int, kind: str) -> None:
    rng = np.random.default_rng(seed)
    A = _random_interval_matrices(rng, 40, n, kind)
    verdicts = {
        "rex_rohn": reg.rex_rohn_regular(A),
        "preconditioned": reg.regular_preconditioned(A),
        "verified_inverse": reg.verified_inverse(A).regular,
        "full_rank": reg.full_rank(A),
    }
    declared = np.zeros(40, dtype=bool)
    for v in verdicts.values():
        assert v.shape == (40,) and v.dtype == bool
        declared |= v
    V = _vertices(A)  # (2^(n n), 40, n, n)
    members = A.lo + (A.hi - A.lo) * rng.random((200, 40, n, n))
    for b in np.flatnonzero(declared):
        s = _det_signs(V[:, b])
        assert (s != 0).all() and (s == s[0]).all(), "declared regular, but vertex determinants change sign"
        d = np.linalg.det(members[:, b])
        assert (np.sign(d) == s[0]).all()
        CASES["vertex_dets"] += len(s)
        CASES["member_dets"] += len(d)


@pytest.mark.parametrize("n", [2, 3])
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(["well", "near_singular", "degenerate", "boundary"]))
@settings(max_examples=25, deadline=None)
def test_declared_regular_has_constant_vertex_determinant_sign(n: int, seed: int, kind: str) -> None:
    _regularity_body(seed, n, kind)


@pytest.mark.slow
@pytest.mark.parametrize("n", [2, 3])
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(["well", "near_singular", "degenerate", "boundary"]))
@settings(max_examples=250, deadline=None)
def test_declared_regular_sweep(n: int, seed: int, kind: str) -> None:
    _regularity_body(seed, n, kind)


def _singular_matrices(rng: np.random.Generator, batch: int, m: int, n: int) -> np.ndarray:
    """Exactly rank-deficient float matrices: one row is an exact sum of two others."""
    S = rng.integers(-8, 9, (batch, m, n)).astype(float) * 2.0 ** rng.integers(-3, 4, (batch, 1, 1))
    S[:, -1] = S[:, 0] + S[:, 1] if m > 2 else S[:, 0]
    return S


@pytest.mark.parametrize("shape", [(2, 2), (3, 3), (6, 6), (3, 5), (6, 7)])
@given(seed=st.integers(0, 2**32 - 1), zero_radius=st.booleans())
@settings(max_examples=25, deadline=None)
def test_never_regular_when_a_singular_member_exists(shape: tuple[int, int], seed: int, zero_radius: bool) -> None:
    rng = np.random.default_rng(seed)
    m, n = shape
    S = _singular_matrices(rng, 30, m, n)
    r = 0.0 if zero_radius else np.abs(rng.standard_normal((30, m, n))) * 10.0 ** rng.uniform(-14, -1, (30, 1, 1))
    A = Interval(S - r * rng.random((30, m, n)), S + r * rng.random((30, m, n)))
    assert not reg.full_rank(A).any()
    assert not reg.full_rank(A.mT).any()
    if m == n:
        assert not reg.rex_rohn_regular(A).any()
        assert not reg.regular_preconditioned(A).any()
        vi = reg.verified_inverse(A)
        assert not vi.regular.any()
        assert np.isinf(vi.inverse.lo).all() and np.isinf(vi.inverse.hi).all()
    CASES["singular_rejected"] += 30


def _arb_inverse(M: np.ndarray) -> list[list[flint.arb]]:
    inv = flint.arb_mat([[flint.arb(v) for v in row] for row in M.tolist()]).inv()
    return [[inv[i, j] for j in range(M.shape[1])] for i in range(M.shape[0])]


def _inverse_body(seed: int, n: int, kind: str) -> None:
    rng = np.random.default_rng(seed)
    A = _random_interval_matrices(rng, 10, n, kind)
    vi = reg.verified_inverse(A)
    assert (vi.regular == reg.inverse_enclosure(A).lo[..., 0, 0].__gt__(-np.inf)).all()
    corners = np.where(rng.random((4, 10, n, n)) < 0.5, A.lo, A.hi)
    members = np.concatenate([A.lo + (A.hi - A.lo) * rng.random((4, 10, n, n)), corners])
    for b in np.flatnonzero(vi.regular):
        for M in members[:, b]:
            inv = _arb_inverse(M)
            for i in range(n):
                for j in range(n):
                    assert flint.arb(vi.inverse.lo[b, i, j]) <= inv[i][j] <= flint.arb(vi.inverse.hi[b, i, j])
            CASES["inverse_entries"] += n * n


@pytest.mark.parametrize("n", [2, 3, 6])
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(["well", "near_singular", "degenerate", "boundary"]))
@settings(max_examples=20, deadline=None)
def test_inverse_enclosure_contains_member_inverses(n: int, seed: int, kind: str) -> None:
    _inverse_body(seed, n, kind)


@pytest.mark.slow
@pytest.mark.parametrize("n", [2, 3, 6])
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(["well", "near_singular", "degenerate"]))
@settings(max_examples=200, deadline=None)
def test_inverse_enclosure_sweep(n: int, seed: int, kind: str) -> None:
    _inverse_body(seed, n, kind)


def test_inverse_of_point_matrix_is_tight() -> None:
    rng = np.random.default_rng(3)
    M = rng.standard_normal((50, 6, 6)) + 6 * np.eye(6)
    inv = reg.inverse_enclosure(Interval.point(M))
    exact = np.linalg.inv(M)
    assert ((inv.lo <= exact + 1e-12) & (exact - 1e-12 <= inv.hi)).all()
    assert ((inv.hi - inv.lo) <= 1e-12 * (1 + np.abs(exact))).all()
    # a wider box: the enclosure is a modest multiple of the true inverse's spread
    A = Interval(M - 1e-3, M + 1e-3)
    vi = reg.verified_inverse(A)
    assert vi.regular.all() and (vi.rho < 1).all()
    w = vi.inverse.hi - vi.inverse.lo
    assert np.median(w) < 1e-2


@given(seed=st.integers(0, 2**32 - 1), n=st.sampled_from([1, 2, 3, 6]),
       kind=st.sampled_from(["positive", "sparse", "diagonal", "triangular"]))
@settings(max_examples=60, deadline=None)
def test_spectral_radius_upper_is_an_upper_bound(seed: int, n: int, kind: str) -> None:
    rng = np.random.default_rng(seed)
    G = rng.random((30, n, n)) * 10.0 ** rng.uniform(-5, 3, (30, 1, 1))
    if kind == "sparse":
        G = G * (rng.random((30, n, n)) < 0.3)
    elif kind == "diagonal":
        G = G * np.eye(n)
    elif kind == "triangular":
        G = np.triu(G)
    bound = reg.spectral_radius_upper(G)
    assert bound.shape == (30,)
    rho = np.max(np.abs(np.linalg.eigvals(G)), axis=-1)
    assert (bound >= rho * (1 - 1e-9)).all()
    if kind == "positive":
        assert (bound <= rho * (1 + 1e-4) + 1e-300).all()  # Collatz-Wielandt is tight at the Perron vector
    with mpmath.workdps(50):
        for b in range(3):
            ev = mpmath.eig(mpmath.matrix(G[b].tolist()), left=False, right=False)
            assert mpmath.mpf(bound[b]) >= max(abs(e) for e in ev) * (1 - mpmath.mpf(10) ** -30)
    CASES["spectral_radius"] += 30


def test_spectral_radius_special_cases() -> None:
    assert (reg.spectral_radius_upper(np.zeros((4, 3, 3))) <= 1e-280).all()  # a few times rounding.ETA
    G = np.ones((2, 2, 2))
    G[1, 0, 0] = np.inf
    b = reg.spectral_radius_upper(G)
    assert 2.0 <= b[0] <= 2.0 * (1 + 1e-12) and b[1] == np.inf
    assert reg.spectral_radius_upper(np.array([[0.5]])) >= 0.5


@given(seed=st.integers(0, 2**32 - 1), n=st.sampled_from([2, 3, 6]))
@settings(max_examples=20, deadline=None)
def test_rex_rohn_bound_matches_eq15_in_high_precision(seed: int, n: int) -> None:
    """The rigorous bound is >= rho(|mid^-1| rad) (eq. 15, mpmath) and close to it."""
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((8, n, n)) + 2 * np.eye(n)
    r = np.abs(rng.standard_normal((8, n, n))) * 10.0 ** rng.uniform(-6, -0.5, (8, 1, 1))
    A = Interval(M - r, M + r)
    bound = reg.rex_rohn_bound(A)
    Ac, D = A.midrad()
    with mpmath.workdps(50):
        for b in range(8):
            inv = mpmath.matrix(Ac[b].tolist()) ** -1
            G = mpmath.matrix(n, n)
            for i in range(n):
                for j in range(n):
                    G[i, j] = sum(abs(inv[i, q]) * mpmath.mpf(D[b, q, j]) for q in range(n))
            ev = mpmath.eig(G, left=False, right=False)
            rho = max(abs(e) for e in ev)
            assert mpmath.mpf(bound[b]) >= rho * (1 - mpmath.mpf(10) ** -9)
            assert bound[b] <= float(rho) * (1 + 1e-5) + 1e-12
            assert (bound[b] < 1) == reg.rex_rohn_regular(A[b]).item()


def test_batch_shapes_and_scalar_batch() -> None:
    rng = np.random.default_rng(0)
    M = rng.standard_normal((2, 3, 4, 4)) + 4 * np.eye(4)
    A = Interval(M - 1e-6, M + 1e-6)
    assert reg.rex_rohn_regular(A).shape == (2, 3)
    assert reg.regular_preconditioned(A).shape == (2, 3)
    assert reg.inverse_enclosure(A).shape == (2, 3, 4, 4)
    assert reg.full_rank(A[..., :3, :]).shape == (2, 3)
    assert reg.rex_rohn_regular(A).all()
    assert reg.rex_rohn_regular(A[0, 0]).shape == ()
    C = np.linalg.inv(M)
    assert reg.regular_preconditioned(A, C).all()
    assert not reg.regular_preconditioned(A, np.zeros((4, 4))).any()  # C = 0 proves nothing
    assert reg.verified_inverse(A, C).regular.all()


def test_full_rank_rectangular() -> None:
    rng = np.random.default_rng(1)
    for m, n in [(6, 7), (6, 9), (7, 6), (3, 5)]:
        M = rng.standard_normal((20, m, n))
        A = Interval(M - 1e-4, M + 1e-4)
        ok = reg.full_rank(A)
        assert ok.all()
        members = A.lo + (A.hi - A.lo) * rng.random((50, 20, m, n))
        sv = np.linalg.svd(members, compute_uv=False)
        assert (sv[..., -1] > 0).all()
        wide = Interval(M - 10.0, M + 10.0)
        assert not reg.full_rank(wide).any()


def test_wide_and_infinite_entries_are_not_regular() -> None:
    A = Interval(-np.ones((3, 3)), np.ones((3, 3)))
    assert not reg.rex_rohn_regular(A)
    E = Interval(np.eye(3), np.eye(3) + np.diag([np.inf, 0.0, 0.0]))
    assert not reg.rex_rohn_regular(E) and not reg.regular_preconditioned(E)
    vi = reg.verified_inverse(E)
    assert not vi.regular and np.isinf(vi.inverse.lo).all()
    assert reg.rex_rohn_regular(Interval.point(np.eye(3)))


def test_bad_input() -> None:
    with pytest.raises(ValueError, match=r"expected shape \(\*batch, n, n\)"):
        reg.rex_rohn_regular(Interval(np.zeros((2, 3)), np.ones((2, 3))))
    with pytest.raises(ValueError, match="expected an Interval"):
        reg.rex_rohn_regular(np.eye(3))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"expected C of shape"):
        reg.regular_preconditioned(Interval.point(np.eye(3)), np.eye(2))
    with pytest.raises(ValueError, match=r"expected shape \(\*batch, m, n\)"):
        reg.full_rank(Interval(np.zeros(3), np.ones(3)))
    with pytest.raises(ValueError, match=r"expected shape \(\*batch, n, n\)"):
        reg.inverse_enclosure(Interval(np.zeros((2, 3)), np.ones((2, 3))))


def test_approximate_inverse_matches_lapack_and_flags_singular_members() -> None:
    from smap_core.arith.regularity import approximate_inverse

    rng = np.random.default_rng(11)
    for n in (1, 3, 6):
        M = rng.normal(size=(4, 5, n, n)) + 3.0 * np.eye(n)
        C = approximate_inverse(M)
        assert C.shape == M.shape
        assert np.max(np.abs(C - np.linalg.inv(M))) < 1e-10 * np.max(np.abs(np.linalg.inv(M)))
    M = rng.normal(size=(4, 3, 3))
    M[1] = 0.0
    M[2] = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.5, 1.0, 7.0]])  # rank 2, exactly
    M[3, 0, 0] = np.inf
    C = approximate_inverse(M)
    assert np.all(np.isfinite(C[0])) and np.allclose(C[0] @ M[0], np.eye(3))
    assert np.all(np.isnan(C[1])) and np.all(np.isnan(C[2])) and np.all(np.isnan(C[3]))


def test_perron_vector_is_positive_and_finite() -> None:
    from smap_core.arith.regularity import _perron_vector

    rng = np.random.default_rng(12)
    G = np.abs(rng.normal(size=(200, 4, 4))) * rng.choice([0.0, 1e-300, 1.0, 1e300], size=(200, 1, 1))
    G[0] = 0.0
    x = _perron_vector(G, 8)
    assert x.shape == (200, 4) and np.all(np.isfinite(x)) and np.all(x > 0.0)
    # a converged vector: G x = rho x for a positive matrix
    P = np.abs(rng.normal(size=(50, 3, 3))) + 0.1
    x = _perron_vector(P, 8)
    rho = np.max(np.abs(np.linalg.eigvals(P)), axis=-1)
    assert np.allclose(np.einsum("bij,bj->bi", P, x), rho[:, None] * x, rtol=1e-8)
