"""Problem (12): two solvers agree, a known model is recovered, the split and the checks work."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ident_helpers import PAPER_A, PAPER_B, simulate_dataset
from tbmpc_cli.stages.inputs import concat_datasets, select_axes
from tbmpc_cli.ident.errors import IdentError
from tbmpc_cli.ident.identify import (
    pair_axes,
    MIN_PAIRS,
    PARAMETERS,
    ReducedRow,
    Regression,
    identify,
    prediction_rms,
    residuals,
    row_data,
    row_upper,
    solve_direct,
    split_by_segment,
)
from tbmpc_cli.logs.dataset import Dataset


def cvxpy_problem_12(X: np.ndarray, U: np.ndarray, Xn: np.ndarray, alpha: float, beta: float,
                     groups: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Problem (12) written out whole (all 8 coefficients, one QP) and solved by cvxpy (Clarabel);
    with ``groups`` (the axis of each pair) each row also gets a free intercept per group (the trim)."""
    a = cp.Variable(8, nonneg=True)  # a_xv, a_xφ, a_v, a_vφ, a_φ, b_x, b_v, b_φ
    c = [0.0, 0.0, 0.0]
    if groups is not None:
        G = (groups[:, None] == np.arange(groups.max() + 1)[None, :]).astype(float)
        cv = cp.Variable((G.shape[1], 3))
        c = [G @ cv[:, 0], G @ cv[:, 1], G @ cv[:, 2]]
    Wx = Xn[:, 0] - X[:, 0] - a[0] * X[:, 1] - a[1] * X[:, 2] - a[5] * U - c[0]
    Wv = Xn[:, 1] - a[2] * X[:, 1] - a[3] * X[:, 2] - a[6] * U - c[1]
    Wp = Xn[:, 2] - a[4] * X[:, 2] - a[7] * U - c[2]
    prob = cp.Problem(cp.Minimize(cp.sum_squares(Wx) + cp.sum_squares(Wv) + cp.sum_squares(Wp)), [a[2] <= alpha, a[4] <= beta])
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    v = a.value
    A = np.array([[1, v[0], v[1]], [0, v[2], v[3]], [0, 0, v[4]]])
    return A, np.array([[v[5]], [v[6]], [v[7]]])


@pytest.fixture(scope="module")
def noisy() -> Dataset:
    # a model with b_x < 0, so the bound b_x >= 0 is active, and realistic noise
    A = PAPER_A.copy()
    B = PAPER_B.copy()
    B[0, 0] = -0.002
    return simulate_dataset(A, B, n=1500, noise=(2e-3, 1e-2, 5e-3), seed=3)


@pytest.mark.parametrize("trim", [False, True])
@pytest.mark.parametrize("alpha,beta", [(1.0, 1.0), (0.95, 0.93), (0.9, 0.97)])
def test_scipy_rows_agree_with_cvxpy_whole_problem(noisy: Dataset, alpha: float, beta: float, trim: bool) -> None:
    X, U, Xn = noisy.pairs()
    r = identify(noisy, alpha=alpha, beta=beta, trim=trim)
    A_cv, B_cv = cvxpy_problem_12(X, U, Xn, alpha, beta, pair_axes(noisy, noisy.axes) if trim else None)
    np.testing.assert_allclose(r.model.A, A_cv, atol=1e-6)
    np.testing.assert_allclose(r.model.B, B_cv, atol=1e-6)
    assert "b_x = 0" in r.active
    if alpha < 0.97:
        assert "a_v = α" in r.active and r.model.A[1, 1] == pytest.approx(alpha, abs=1e-12)
    if beta < 0.93:
        assert r.model.A[2, 2] == pytest.approx(beta, abs=1e-12)


def test_recovers_known_model_from_simulated_linear_data() -> None:
    ds = simulate_dataset(n=1500, noise=(1e-5, 1e-4, 1e-4), seed=1)
    r = identify(ds, alpha=1.0, beta=1.0)
    np.testing.assert_allclose(r.model.A, PAPER_A, atol=1e-3)
    np.testing.assert_allclose(r.model.B, PAPER_B, atol=1e-3)
    # residual RMS is the noise level; W_k are exactly the residuals of the fitted model
    np.testing.assert_allclose(r.model.residual_rms, [1e-5, 1e-4, 1e-4], rtol=0.1)
    np.testing.assert_allclose(r.W, residuals(ds, ds.axes, r.model.A, r.model.B), atol=1e-13)
    assert r.model.n_samples == 2 * (1500 - 1) - 2 * 5  # both axes, minus the 5 segment borders each


def test_bounds_from_config_and_structure(noisy: Dataset) -> None:
    from tbmpc_cli.core.config import load_config

    cfg = load_config("pipelines/ardrone2.yaml")
    r = identify(noisy, alpha=cfg.identification.alpha, beta=cfg.identification.beta)
    A, B = r.model.A, r.model.B
    assert (r.model.alpha, r.model.beta) == (0.97, 0.97)
    assert A[0, 0] == 1 and A[1, 0] == A[2, 0] == A[2, 1] == 0
    assert np.all(A[[0, 0, 1, 1, 2], [1, 2, 1, 2, 2]] >= 0) and np.all(B >= 0)
    assert A[1, 1] <= 0.97 + 1e-15 and A[2, 2] <= 0.97 + 1e-15


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    m=st.integers(MIN_PAIRS, 200),
    up=st.floats(0.0, 1.5),
)
def test_reduced_solve_equals_direct_and_satisfies_kkt(seed: int, m: int, up: float) -> None:
    rng = np.random.default_rng(seed)
    Phi = rng.normal(size=(m, 3)) * [1.0, 0.3, 2.0]
    y = Phi @ rng.normal(size=3) + 0.1 * rng.normal(size=m)
    upper = np.array([up, np.inf, np.inf])
    th = ReducedRow.build(Phi, y, 1, "test").solve(upper)
    np.testing.assert_allclose(th, solve_direct(Phi, y, upper), atol=1e-9)
    # KKT of min ||Φθ − y||² on 0 <= θ <= upper: gradient g = Φᵀ(Φθ − y)
    g = Phi.T @ (Phi @ th - y)
    scale = np.linalg.norm(Phi, axis=0) * (np.linalg.norm(y) + 1)
    for gi, ti, ui, si in zip(g, th, upper, scale):
        if ui <= 1e-9:
            assert 0.0 <= ti <= ui  # pinned by the bounds
        elif 1e-9 < ti < ui - 1e-9:
            assert abs(gi) <= 1e-8 * si
        elif ti <= 1e-9:
            assert gi >= -1e-8 * si
        else:
            assert gi <= 1e-8 * si


def test_row_structure() -> None:
    X = np.arange(12.0).reshape(4, 3)
    U = np.array([1.0, 2, 3, 4])
    Xn = X + 1
    Phi, y = row_data(X, U, Xn, 0)
    np.testing.assert_array_equal(Phi, np.c_[X[:, 1], X[:, 2], U])
    np.testing.assert_array_equal(y, np.ones(4))
    Phi, y = row_data(X, U, Xn, 2)
    np.testing.assert_array_equal(Phi, np.c_[X[:, 2], U])
    np.testing.assert_array_equal(y, Xn[:, 2])
    assert row_upper(1, 0.9, 0.8).tolist() == [0.9, np.inf, np.inf]
    assert row_upper(2, 0.9, 0.8).tolist() == [0.8, np.inf]
    assert [len(p) for p in PARAMETERS] == [3, 3, 2]


def test_pairs_across_segments_and_invalid_samples_are_not_used() -> None:
    ds = simulate_dataset(n=1200, noise=(1e-6, 1e-6, 1e-6), segments=1, seed=2)
    clean = identify(ds, alpha=1.0, beta=1.0).model
    # a jump at k = 600 in a new segment, and garbage on samples flagged not valid
    X = {a: ds.X[a].copy() for a in ds.X}
    seg = ds.segment.copy()
    valid = ds.valid.copy()
    for a in X:
        X[a][600:, 0] += 5.0  # a position offset at a segment start
        X[a][300:310] = 7.0
    seg[600:] = 1
    valid[300:310] = False
    bad = Dataset(t=ds.t, segment=seg, valid=valid, X=X, U=ds.U, tau=ds.tau)
    m = identify(bad, alpha=1.0, beta=1.0).model
    np.testing.assert_allclose(m.A, clean.A, atol=1e-6)
    np.testing.assert_allclose(m.B, clean.B, atol=1e-6)
    assert m.n_samples == clean.n_samples - 2 * (1 + 11)


@pytest.mark.parametrize("segments,held", [(1, 1), (3, 1), (6, 1), (12, 2)])
def test_split_by_segment(segments: int, held: int) -> None:
    ds = simulate_dataset(n=1200, segments=segments, seed=4, axes=("x",))
    train, val, text = split_by_segment(ds)
    tm, vm = train.pair_mask(), val.pair_mask()
    assert not np.any(tm & vm)  # no pair in both parts
    assert len(np.unique(val.segment[:-1][vm])) == held
    assert 0.1 < vm.sum() / (tm.sum() + vm.sum()) < 0.4
    assert "held out" in text


def test_held_out_errors_are_small_for_a_model_that_generated_the_data() -> None:
    ds = simulate_dataset(n=1500, noise=(1e-6, 1e-6, 1e-6), seed=5)
    r = identify(ds, alpha=1.0, beta=1.0)
    v = r.validation
    assert v is not None and v.horizon == 20 and v.n_windows > 100
    assert np.all(v.one_step_rms < 2e-6)
    assert np.all(v.multi_step_rms < 1e-4)
    # the n-step error of the true model on noiseless data is zero
    clean = simulate_dataset(n=400, noise=(0.0, 0.0, 0.0), seed=6)
    e, n = prediction_rms(clean, clean.axes, PAPER_A, PAPER_B, 20)
    lengths = np.bincount(clean.segment)
    assert n == 2 * int(np.sum(np.maximum(lengths - 20, 0)))  # windows of 20 pairs inside each segment, 2 axes
    assert np.all(e < 1e-12)
    # and a wrong model has a larger 20-step error than one-step error
    e_wrong, _ = prediction_rms(clean, clean.axes, PAPER_A * 0.99, PAPER_B, 20)
    assert e_wrong[0] > 1e-3


# --------------------------------------------------------------------------- bad input


def test_too_few_samples() -> None:
    ds = simulate_dataset(n=20, segments=1, axes=("x",))
    with pytest.raises(IdentError, match=r"only 19 usable one-step pairs .* at least 30"):
        identify(ds)


def test_all_samples_flagged() -> None:
    ds = simulate_dataset(n=200, segments=1)
    ds.valid[:] = False
    with pytest.raises(IdentError, match="all 200 samples are flagged"):
        identify(ds)
    # with the ingest flags recorded, the message names the flag that removed most and what to do
    from tbmpc_cli.logs.flags import NEAR_GAP, SPARSE_POSE

    flags = np.full(200, SPARSE_POSE)
    flags[:20] |= NEAR_GAP
    ds.extra["flags"] = flags
    with pytest.raises(IdentError, match=r"flag 'sparse_pose' removed 200 of 200 grid samples \(also near_gap 20\); "
                                         r"fewer than 5 pose samples per smoothing window"):
        identify(ds)


def test_no_excitation_zero_input() -> None:
    ds = simulate_dataset(n=300, segments=1)
    for a in ds.U:
        ds.U[a][:] = 0.0
    with pytest.raises(IdentError, match=r"regressor U of row 1 .* zero in every usable sample"):
        identify(ds)


def test_no_excitation_collinear() -> None:
    ds = simulate_dataset(n=300, segments=1)
    for a in ds.U:
        ds.U[a][:] = 2.0 * ds.X[a][:, 2]  # the input is a copy of the tilt: no independent excitation
    with pytest.raises(IdentError, match=r"nearly\) collinear \(condition number .*φ \+0.71·U ≈ 0"):
        identify(ds)


def test_alpha_out_of_range() -> None:
    with pytest.raises(IdentError, match=r"alpha\) = 1.5: must be in \[0, 1\]"):
        identify(simulate_dataset(n=200), alpha=1.5)


def test_concat_keeps_segments_apart_and_axis_selection() -> None:
    a = simulate_dataset(n=300, segments=2, seed=1)
    b = simulate_dataset(n=300, segments=2, seed=2)
    ab = concat_datasets([a, b])
    assert len(np.unique(ab.segment)) == 4
    assert ab.pair_mask().sum() == a.pair_mask().sum() + b.pair_mask().sum()
    assert select_axes(ab, None, "y") == ["y"]
    with pytest.raises(IdentError, match="--axis 'z'"):
        select_axes(ab, None, "z")
    only_x = simulate_dataset(n=100, axes=("x",))
    with pytest.raises(IdentError, match="no data for axis 'y'"):
        select_axes(only_x, None, "y")


def test_regression_fit_matches_identify(noisy: Dataset) -> None:
    reg = Regression.from_dataset(noisy, noisy.axes)
    A, B, W = reg.fit(0.96, 0.95)
    r = identify(noisy, alpha=0.96, beta=0.95)
    np.testing.assert_allclose(A, r.model.A, atol=1e-14)
    np.testing.assert_allclose(B, r.model.B, atol=1e-14)
    np.testing.assert_allclose(W, r.W, atol=1e-14)


@settings(max_examples=30, deadline=None)
@given(lengths=st.lists(st.integers(1, 60), min_size=1, max_size=12), drop=st.integers(0, 10_000))
def test_split_property_disjoint_and_complete(lengths: list[int], drop: int) -> None:
    n = sum(lengths)
    seg = np.repeat(np.arange(len(lengths)), lengths)
    valid = np.random.default_rng(drop).random(n) > 0.1
    X = {"x": np.zeros((n, 3))}
    U = {"x": np.zeros(n)}
    ds = Dataset(t=np.arange(n) * 0.05, segment=seg, valid=valid, X=X, U=U, tau=0.05)
    train, val, _ = split_by_segment(ds)
    full, tm, vm = ds.pair_mask(), train.pair_mask(), val.pair_mask()
    assert not np.any(tm & vm) and not np.any((tm | vm) & ~full)
    # every usable pair lands in one part, except the one pair cut when a lone segment is split
    lost = int(full.sum() - tm.sum() - vm.sum())
    used_segments = len(np.unique(seg[:-1][full]))
    assert lost == 0 or (used_segments == 1 and lost <= 1)
    if used_segments >= 2:
        # held-out segments are whole segments
        for s in np.unique(seg[:-1][vm]):
            assert not np.any(tm & (seg[:-1] == s))


def test_trim_recovers_the_model_under_a_hover_tilt_bias() -> None:
    """A tilt bias φ₀ per axis (the vehicle hovers tilted: X⁺ = A X + B U + c with c = −A[:, 2] φ₀ + …):
    with the trim the fit recovers A, B and each axis's c; without it a_vφ is biased. W keeps c."""
    bias = {"x": 0.0105, "y": -0.0100}
    ds = simulate_dataset(n=3000, noise=(1e-5, 2e-4, 2e-4), seed=4, trim={a: -PAPER_A[:, 2] * b for a, b in bias.items()})
    r = identify(ds, alpha=1.0, beta=1.0, trim=True)
    np.testing.assert_allclose(r.model.A, PAPER_A, atol=2e-3)
    np.testing.assert_allclose(r.model.B, PAPER_B, atol=2e-3)
    per_axis = r.model.extra["trim"]["per_axis"]
    for a, b in bias.items():
        np.testing.assert_allclose(per_axis[a]["c"], -PAPER_A[:, 2] * b, atol=3e-5)
        assert per_axis[a]["hover_tilt_rad"] == pytest.approx(b, rel=0.05)
    # W = X⁺ − A X − B U keeps the trim: its mean on each axis's pairs is that axis's c
    n = len(r.W) // 2
    np.testing.assert_allclose(r.W[:n].mean(axis=0), per_axis["x"]["c"], atol=2e-5)
    np.testing.assert_allclose(r.W[n:].mean(axis=0), per_axis["y"]["c"], atol=2e-5)
    plain = identify(ds, alpha=1.0, beta=1.0, trim=False)
    assert abs(plain.model.A[1, 2] - PAPER_A[1, 2]) > 5 * abs(r.model.A[1, 2] - PAPER_A[1, 2])


def test_velocity_input_report_and_b_v_zero() -> None:
    """b_v's share is reported over gτ with the held-out 20-step error both ways; velocity_input False fixes b_v = 0."""
    noisy = simulate_dataset(n=1500, noise=(1e-5, 1e-4, 1e-4), seed=5)
    r = identify(noisy, alpha=1.0, beta=1.0)
    vi = r.model.extra["velocity_input"]
    assert vi["b_v_over_g_tau"] == pytest.approx(r.model.B[1, 0] / (9.80665 * noisy.tau))
    assert vi["a_vphi_over_g_tau"] == pytest.approx(r.model.A[1, 2] / (9.80665 * noisy.tau))
    assert len(vi["multi_step_rms_b_v_free"]) == 3 and len(vi["multi_step_rms_b_v_zero"]) == 3
    z = identify(noisy, alpha=1.0, beta=1.0, velocity_input=False)
    assert z.model.B[1, 0] == 0.0 and "b_v = 0" in z.active
    # the data have b_v = PAPER_B[1] > 0 and little noise: fixing it at 0 predicts clearly worse on held-out data
    assert vi["multi_step_rms_b_v_zero"][1] > 2 * vi["multi_step_rms_b_v_free"][1]
