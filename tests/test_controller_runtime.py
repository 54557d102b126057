"""The online law: QP (10) against an independent cvxpy solution, the fallback, waypoint refusals."""

from __future__ import annotations

import dataclasses

import cvxpy as cp
import numpy as np
import pytest

import controller_helpers as h
from tbmpc_cli import TubeMPC
from tbmpc_cli.controller.artifact import ControllerArtifact


@pytest.fixture(scope="module")
def art() -> ControllerArtifact:
    a = h.paper_controller()
    a.solver = dataclasses.replace(a.solver, time_limit=0.0)  # no wall-clock dependence in tests
    return a


def qp10_cvxpy(a: ControllerArtifact, x0: np.ndarray, r: float) -> float:
    """QP (10) written from the paper with cvxpy and solved by Clarabel (an interior-point
    method: independent of OSQP) to a tight tolerance; returns Ū_0."""
    prob, U = h.qp10_problem(a, x0, r)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    assert prob.status == cp.OPTIMAL
    return float(U.value[0])


def closed_loop(ctl: TubeMPC, a: ControllerArtifact, steps: int, refs: dict[int, float], seed: int):
    rng = np.random.default_rng(seed)
    V = a.W.vertices
    x = ctl.nominal_state
    for k in range(steps):
        if k in refs:
            ctl.set_reference(refs[k])
        xb = ctl.nominal_state
        u = ctl.step(x)
        yield k, x, xb, u
        w = V[rng.integers(len(V))] * rng.uniform(0.5, 1.0)
        x = a.A @ x + a.B[:, 0] * u + w


def test_nominal_moves_equal_an_independent_qp_solution(art):
    ctl = TubeMPC(art, axis="x")
    ctl.reset([0.0, 0.0, 0.0], reference=0.25)
    refs = {50: 0.5, 90: 0.35, 120: 0.6}
    worst = 0.0
    checked = 0
    for k, x, xb, u in closed_loop(ctl, art, 200, refs, seed=0):
        assert not ctl.last.fallback
        if k % 8 == 0 or k in refs:
            ref = ctl.reference
            worst = max(worst, abs(ctl.nominal_input - qp10_cvxpy(art, xb, ref)))
            checked += 1
        # the law itself: U = Ū + K (X − X̄), X̄⁺ = A X̄ + B Ū
        assert u == pytest.approx(ctl.nominal_input + float(art.K[0] @ (x - xb)), abs=1e-14)
        np.testing.assert_allclose(ctl.nominal_state, art.A @ xb + art.B[:, 0] * ctl.nominal_input, atol=1e-15)
    assert checked >= 25
    print(f"max |Ū_osqp − Ū_cvxpy| over {checked} states: {worst:.2e}")
    assert worst < 2e-3
    # at the end the nominal state sits at the waypoint (the terminal law is a stable equilibrium)
    assert abs(ctl.nominal_state[0] - 0.6) < 0.01


def test_fallback_is_the_previous_plans_tail_extended_by_K(art):
    ctl = TubeMPC(art, axis="x")
    ctl.reset([0.0, 0.0, 0.0], reference=0.3)
    ctl.step([0.0, 0.0, 0.0])
    plan = ctl._plan.u.copy()  # the checked plan of step 0
    xb1 = ctl.nominal_state
    ctl.qp.solver.update_settings(max_iter=1, eps_abs=1e-15, eps_rel=1e-15)  # every later solve stops unsolved
    xs = [xb1]
    ubars = []
    for k in range(1, 400):
        xb = ctl.nominal_state
        U = ctl.step(xb + np.array([0.01, 0.0, 0.0]))
        assert ctl.last.fallback and ctl.last.status != "solved" and ctl.fallbacks == k
        assert np.isfinite(U)
        ubars.append(ctl.nominal_input)
        xs.append(ctl.nominal_state)
    # the first N−1 fallback moves are exactly the tail of the step-0 plan
    np.testing.assert_array_equal(ubars[: art.N - 1], plan[1:])
    # afterwards the terminal law K (X̄ − X_r) holds (to rounding: plan states are propagated from X̄_k)
    x_r = np.array([0.3, 0.0, 0.0])
    for k in range(art.N, 60):
        assert ubars[k] == pytest.approx(float(art.K[0] @ (xs[k] - x_r)), abs=1e-12)
    # feasible by construction: nominal stays in X̄, moves in Ū, and converges to the waypoint
    X = np.array(xs)
    assert np.all(X >= art.x_lo - 1e-12) and np.all(X <= art.x_hi + 1e-12)
    assert np.all(np.abs(ubars) <= max(-art.u_lo, art.u_hi) + 1e-12)
    assert abs(X[-1, 0] - 0.3) < 1e-3


def test_waypoints_outside_the_admissible_set_are_refused(art):
    ctl = TubeMPC(art, axis="x")
    ctl.reset([0.0, 0.0, 0.0], reference=0.2)
    with pytest.raises(ValueError, match="outside the tightened position range"):
        ctl.set_reference(art.x_hi[0] + 0.01)
    with pytest.raises(ValueError, match="not reachable"):
        ctl.set_reference(1.3)  # inside X̄ but too far for N = 30 steps at |v| <= 0.36
    with pytest.raises(ValueError, match="finite"):
        ctl.set_reference(float("nan"))
    assert ctl.reference == 0.2  # the previous waypoint is kept and still works
    u = [ctl.step(ctl.nominal_state) for _ in range(5)]
    assert not ctl.last.fallback and np.all(np.isfinite(u))
    with pytest.raises(ValueError, match="not reachable"):
        TubeMPC(art, axis="x").reset([1.38, 0.36, 0.139], reference=1.0)  # too fast toward the edge
    with pytest.raises(ValueError, match="axis 'z'"):
        TubeMPC(art, axis="z")
    with pytest.raises(ValueError, match="3 finite numbers"):
        ctl.step([0.0, np.inf, 0.0])


def test_a_refused_waypoint_leaves_no_trace_and_reset_is_not_a_cold_start(art):
    """Trial solves run on the probe QP: after a refusal the controller continues exactly as if the
    waypoint had never been asked for, and the first step after reset starts from the accepted plan."""
    a, b = TubeMPC(art, axis="x"), TubeMPC(art, axis="x")
    for ctl in (a, b):
        ctl.reset([0.0, 0.0, 0.0], reference=0.0)
    assert a.last is None
    steps_a, steps_b = [], []
    for k in range(40):
        if k == 10:
            with pytest.raises(ValueError):
                a.set_reference(float(art.x_hi[0]) + 1.0)  # outside X̄: refused before any solve
            with pytest.raises(ValueError, match="not reachable|not admissible"):
                a.set_reference(float(art.x_hi[0]) * 0.999)  # far: the probe's trial fails
        steps_a.append(a.step(a.nominal_state))
        steps_b.append(b.step(b.nominal_state))
        assert a.last.iterations == b.last.iterations
    assert steps_a == steps_b  # bit for bit
    c = TubeMPC(art, axis="x")
    c.reset([0.0, 0.0, 0.0], reference=0.05)
    c.step(c.nominal_state)
    assert not c.last.fallback and c.last.iterations <= 25
