"""Raković et al. 2005 Algorithm 1: published/derived references and a property test."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.linalg import solve_discrete_are
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

from tbmpc_cli.core.errors import SetsError
from tbmpc_cli.sets.mrpi import mrpi_outer
from tbmpc_cli.core.polytope import Polytope, spread_directions

from paper import A as PA, B as PB, K as PK, residual_cloud

RAKOVIC_AK = np.array([[1.0, 1.0], [0.0, 1.0]]) + np.array([[1.0], [1.0]]) @ -np.array([[1.17, 1.03]])


@pytest.mark.parametrize("eps, s, alpha, M", [(1e-4, 10, 1.92e-5, 2.5974), (1e-2, 6, 2.367e-3, None)])
def test_rakovic_2005_example(eps, s, alpha, M):
    np.testing.assert_allclose(RAKOVIC_AK, [[-0.17, -0.03], [-1.17, -0.03]])
    Z = mrpi_outer(RAKOVIC_AK, Polytope.from_box([-1, -1], [1, 1]), eps)
    assert Z.s == s
    assert Z.alpha == pytest.approx(alpha, rel=2e-3)
    if M is not None:
        assert Z.M == pytest.approx(M, rel=1e-4)


def test_mayne_2005_example_tightening():
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    R = np.array([[0.01]])
    P = solve_discrete_are(A, B, np.eye(2), R)
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(K, -np.array([[0.6609, 1.3261]]), atol=1e-4)
    Z = mrpi_outer(A + B @ K, Polytope.from_box([-0.1, -0.1], [0.1, 0.1]), 1e-4)
    assert Z.support(np.array([0.0, 1.0])) == pytest.approx(0.2500, abs=1e-3)
    hkz = Z.support(K.ravel())
    assert hkz == pytest.approx(0.2974, abs=1e-3)
    assert 2 - Z.support(np.array([0.0, 1.0])) == pytest.approx(1.75, abs=1e-3)
    assert 1 - hkz == pytest.approx(0.7026, abs=1e-3)


def test_alpha_sequence_is_not_monotone_for_the_paper_system():
    """docs/design.md §4: α°(s) climbs to about 8 near s = 20 and stays above 1 until s ≈ 40–45 (W-dependent)."""
    Z = mrpi_outer(PA + PB @ PK, Polytope.from_points(residual_cloud()), 1e-4, scale=[1.2, 1.0, 0.3])
    h = np.array(Z.alpha_history)
    assert 5 < h.max() < 12 and 10 <= int(h.argmax()) + 1 <= 30
    assert h[30] > 1 and h[80] < 1
    assert Z.s > 100  # a stop at the first α°(s) dip would be wrong


def _long_sum_support(AK, V, D, L):
    """Reference h_{F_L}(d) = Σ_{i<L} max_v dᵀ A_K^i v (independent of the code under test)."""
    total = np.zeros(len(D))
    M = D.copy()
    for _ in range(L):
        total += (M @ V.T).max(axis=1)
        M = M @ AK
    return total


@st.composite
def stable_systems(draw):
    n = draw(st.integers(2, 4))
    seed = draw(st.integers(0, 2**32 - 1))
    rho = draw(st.floats(0.2, 0.85))
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n, n))
    AK = rho * M / max(np.abs(np.linalg.eigvals(M)))
    # W: hull of random points around the origin, with a box inside so 0 is interior
    radii = rng.uniform(0.2, 1.0, n)
    pts = np.vstack([rng.normal(size=(12, n)) * radii, np.diag(0.1 * radii), -np.diag(0.1 * radii)])
    eps = draw(st.sampled_from([1e-2, 1e-3, 1e-4]))
    return AK, pts, eps


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stable_systems())
def test_faces_bracket_the_mrpi_and_Z_is_rpi(system):
    AK, pts, eps = system
    n = AK.shape[0]
    W = Polytope.from_points(pts)
    Z = mrpi_outer(AK, W, eps, n_directions=60)
    V = pts[ConvexHull(pts).vertices]
    D = Z.outer.H
    ref = _long_sum_support(AK, V, D, 400)
    # every face is at or above the mRPI's support and within ε‖d‖₁ of it (∞-norm ε, scale 1)
    assert np.all(Z.outer.h >= ref - 1e-9)
    assert np.all(Z.outer.h <= ref + eps * np.abs(D).sum(axis=1) + 1e-9)
    # Z is RPI, checked independently: (i) the certificate A_K^s W ⊆ α W on the hull of the points
    hull = ConvexHull(pts)
    F, g = hull.equations[:, :-1], -hull.equations[:, -1]
    AKs = np.linalg.matrix_power(AK, Z.s)
    assert np.all(F @ AKs @ V.T <= Z.alpha * g[:, None] + 1e-12)
    # (ii) support inequality h_Z(A_Kᵀ d) + h_W(d) <= h_Z(d) on many directions, supports recomputed here
    Dr = spread_directions(n, 200, seed=7)
    c = 1 / (1 - Z.alpha)
    hz = lambda DD: c * _long_sum_support(AK, V, DD, Z.s)  # noqa: E731
    assert np.all(hz(Dr @ AK) + (Dr @ V.T).max(axis=1) <= hz(Dr) + 1e-9)


def test_exact_membership_against_an_independent_lp():
    AK = PA + PB @ PK
    W = Polytope.from_points(residual_cloud(300, seed=4))
    Z = mrpi_outer(AK, W, 1e-2, scale=[1.2, 1.0, 0.3])
    D = spread_directions(3, 12, seed=2)
    boundary = Z.support_points(D)
    assert np.all(Z.contains(0.999 * boundary))
    assert not np.any(Z.contains(1.002 * boundary))
    # ∞-norm distance to Z against the primal generator LP written here:
    # min r  s.t.  −r <= z − (1−α)⁻¹ Σ_iv λ_iv A_K^i w_v <= r,  λ_i in the simplex
    rng = np.random.default_rng(5)
    probes = rng.uniform(-1, 1, (8, 3)) * Z.support(np.eye(3))
    G = Z.generators / (1 - Z.alpha)
    s, nv, n = G.shape
    Gm = G.transpose(2, 0, 1).reshape(n, s * nv)
    A_ub = np.block([[Gm, -np.ones((n, 1))], [-Gm, -np.ones((n, 1))]])
    A_eq = np.hstack([np.kron(np.eye(s), np.ones((1, nv))), np.zeros((s, 1))])
    cost = np.r_[np.zeros(s * nv), 1.0]
    dist = Z.distance(probes)
    for z, got in zip(probes, dist):
        res = linprog(cost, A_ub=A_ub, b_ub=np.r_[z, -z], A_eq=A_eq, b_eq=np.ones(s), bounds=(0, None))
        assert res.status == 0
        assert got == pytest.approx(res.fun, abs=1e-7)
    assert np.any(dist > 0) and np.any(dist == 0)
    np.testing.assert_array_equal(Z.contains(probes, tol=1e-9), dist <= 1e-9)


@pytest.mark.parametrize(
    "points, match",
    [
        (np.c_[np.random.default_rng(0).normal(size=(50, 2)), np.zeros(50)], "flat cloud"),
        (np.random.default_rng(1).uniform(0.1, 1.0, (50, 3)), "origin in its interior"),
    ],
)
def test_W_without_interior_origin_is_refused(points, match):
    with pytest.raises(SetsError, match=match):
        mrpi_outer(PA + PB @ PK, Polytope.from_points(points), 1e-4)


def test_non_schur_is_refused():
    with pytest.raises(SetsError, match="not Schur"):
        mrpi_outer(PA, Polytope.from_box(-np.ones(3), np.ones(3)), 1e-4)  # open loop: eigenvalue 1
