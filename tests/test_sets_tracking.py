"""The tracking set Ω_t (Limon et al. 2008 §4): steady states, invariance checked by independent
LPs, finite determination, the admissible waypoint range, and its place in sets.json."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from scipy.optimize import linprog

import controller_helpers as h
from tbmpc_cli.stages.sets import load_sets, save_sets
from tbmpc_cli.core.errors import SetsError
from tbmpc_cli.sets.tracking import steady_state_map, tracking_set


@pytest.fixture(scope="module")
def design():
    return h.paper_design()


def test_steady_states_are_the_positions_at_rest(design):
    M = steady_state_map(design.A, design.B)
    np.testing.assert_allclose(M, [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    # a model whose input holds a tilt offset at rest: (A − I) x_s + B u_s = 0 still holds
    A = design.A.copy()
    A[2, 0] = -0.01  # the tilt loop sees the position: u_s ≠ 0 at a non-zero position
    M2 = steady_state_map(A, design.B)
    np.testing.assert_allclose(np.hstack([A - np.eye(3), design.B]) @ M2, 0.0, atol=1e-12)
    assert M2[0] == 1.0 and abs(M2[3]) > 1e-3
    with pytest.raises(SetsError, match="steady states"):
        steady_state_map(np.eye(3), np.zeros((3, 1)))  # everything is a steady state


def test_omega_t_is_invariant_and_admissible_by_independent_lps(design):
    """For every row i of Ω_t: max over Ω_t of H_i A_w w <= h_i (one HiGHS LP per row, no vertices),
    and max over Ω_t of each constraint row <= its bound."""
    ts = design.tracking
    A, B, K = design.A, design.B, design.K
    AK = A + B @ K
    Mx, Mu = ts.Mtheta[:3], ts.Mtheta[3]
    Aw = np.block([[AK, (B[:, 0] * (Mu - float(K[0] @ Mx)))[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]])
    H, hh = ts.omega.H, ts.omega.h
    free = [(None, None)] * 4
    worst = -np.inf
    for i in range(len(hh)):
        res = linprog(-(H[i] @ Aw), A_ub=H, b_ub=hh, bounds=free, method="highs")
        assert res.status == 0
        worst = max(worst, -res.fun - hh[i])
    assert worst <= 1e-9, worst
    # admissible: x ∈ X̄, K x + (M_u − K M_x) θ ∈ Ū, and the steady state in λ_t (X̄ × Ū)
    rows = [(np.r_[row, 0.0], b) for row, b in zip(design.Xbar.H, design.Xbar.h)]
    g = Mu - float(K[0] @ Mx)
    rows += [(np.r_[s * K[0], s * g], b) for s, b in zip(design.Ubar.H[:, 0], design.Ubar.h)]
    rows += [(np.r_[0.0, 0.0, 0.0, row @ Mx], ts.lambda_t * b) for row, b in zip(design.Xbar.H, design.Xbar.h)]
    for d, b in rows:
        res = linprog(-d, A_ub=H, b_ub=hh, bounds=free, method="highs")
        assert res.status == 0 and -res.fun <= b + 1e-9
    # finitely determined (λ_t < 1) and irredundant
    assert 0 < ts.index < 500
    assert len(ts.omega.minimal().h) == len(hh)


def test_the_admissible_range_is_lambda_t_of_the_tightened_position_range(design):
    ts = design.tracking
    lo_x, hi_x = -design.Xbar.h[3], design.Xbar.h[0]
    assert ts.theta_lo == pytest.approx(ts.lambda_t * lo_x, rel=1e-12)
    assert ts.theta_hi == pytest.approx(ts.lambda_t * hi_x, rel=1e-12)
    # every admissible steady state (x_s, θ) is in Ω_t, a slightly larger one is not
    for th in np.linspace(ts.theta_lo, ts.theta_hi, 9):
        assert ts.omega.contains(np.r_[ts.Mtheta[:3] * th, th], tol=1e-9)
    assert not ts.omega.contains(np.r_[ts.Mtheta[:3] * ts.theta_hi * 1.01, ts.theta_hi * 1.01], tol=1e-9)
    # its projection on x̄ is far larger than the paper law's X̄f(0): it reaches both ends of X̄
    V = ts.omega.vertex_enumeration()
    assert V[:, 0].max() > 0.9 * hi_x and V[:, 0].min() < 0.9 * lo_x
    Vf = design.Xf0.vertex_enumeration()
    assert V[:, 0].max() - V[:, 0].min() > 1.8 * (Vf[:, 0].max() - Vf[:, 0].min())


def test_lambda_t_must_be_below_one(design):
    with pytest.raises(SetsError, match=r"lambda_t must lie in \(0, 1\)"):
        tracking_set(design.A, design.B, design.K, design.Xbar, design.Ubar, 1.0)


def test_sets_json_round_trips_and_a_resigned_edit_of_omega_t_is_refused(design, tmp_path):
    p = tmp_path / "sets.json"
    save_sets(p, design)
    back = load_sets(p)
    # to the ulp: Polytope re-normalises its rows on construction
    np.testing.assert_allclose(back.tracking.omega.H, design.tracking.omega.H, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(back.tracking.omega.h, design.tracking.omega.h, rtol=1e-14, atol=1e-15)
    assert back.tracking.theta_lo == design.tracking.theta_lo and back.tracking.index == design.tracking.index
    from tbmpc_cli.core.artifacts import _canonical

    for edit, message in [
        (lambda d: d["tracking"]["Omega_t"].update(h=[v * 1.2 for v in d["tracking"]["Omega_t"]["h"]]), "Ω_t is not"),
        (lambda d: d["tracking"].update(Mtheta=[1.0, 0.1, 0.0, 0.0]), "M_θ"),
        (lambda d: d["Xbar"].update(h=d["X"]["h"]), "X ⊖ Z"),
        (lambda d: d.update(schema="tbmpc.sets/1"), "earlier tbmpc"),
    ]:
        doc = json.loads(p.read_text())
        edit(doc)
        doc["checksum"] = hashlib.sha256(_canonical(doc)).hexdigest()
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps(doc))
        with pytest.raises(SetsError, match=message):
            load_sets(bad)
