"""The online law, both laws × both solvers: the nominal QP against an independent cvxpy solution,
the fallback, waypoint acceptance and refusals, clipping and the tube excess."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys

import cvxpy as cp
import numpy as np
import pytest

import controller_helpers as h
from tbmpc_cli import TubeMPC
from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.controller.compare import jump_grid
from tbmpc_cli.controller.solvers import DaqpSolver, Solution


@pytest.fixture(scope="module")
def base() -> TubeDesign:
    a = h.paper_controller()
    a.solver = dataclasses.replace(a.solver, time_limit=0.0)  # no wall-clock dependence in tests
    return a


def variant(a: TubeDesign, law: str, solver: str = "daqp") -> TubeDesign:
    return dataclasses.replace(a, law=law, solver=dataclasses.replace(a.solver, name=solver))


def reference_move(a: TubeDesign, x0: np.ndarray, r: float) -> tuple[float, float]:
    """Ū_0 (and θ for tracking) of the law's QP written from the papers with cvxpy and solved by
    Clarabel (an interior-point method, independent of DAQP and OSQP) to a tight tolerance."""
    if a.law == "tracking":
        prob, U, th = h.tracking_problem(a, x0, r)
    else:
        prob, U = h.qp10_problem(a, x0, r)
        th = None
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    assert prob.status == cp.OPTIMAL
    return float(U.value[0]), (float(th.value) if th is not None else float("nan"))


def closed_loop(ctl: TubeMPC, a: TubeDesign, steps: int, refs: dict[int, float], seed: int):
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


@pytest.mark.parametrize("law,solver,tol", [("tracking", "daqp", 1e-6), ("paper", "daqp", 1e-6),
                                            ("tracking", "osqp", 5e-3), ("paper", "osqp", 2e-3)])
def test_nominal_moves_equal_an_independent_qp_solution(base, law, solver, tol):
    art = variant(base, law, solver)
    ctl = TubeMPC(art, axis="x")
    ctl.reset([0.0, 0.0, 0.0], reference=0.25)
    # far jumps for tracking; the paper law only accepts waypoints close to the nominal state
    refs = {50: 1.2, 90: -0.1, 120: 0.9} if law == "tracking" else {50: 0.5, 90: 0.35, 120: 0.6}
    worst = 0.0
    checked = 0
    for k, x, xb, u in closed_loop(ctl, art, 200, refs, seed=0):
        # DAQP solves exactly; OSQP (ADMM, ρ adapted) may stop at its iteration budget right after a far
        # jump of the tracking law, and the step then falls back to the checked shifted plan
        assert solver == "osqp" or not ctl.last.fallback
        if (k % 8 == 0 or k in refs) and not ctl.last.fallback:
            u0, th = reference_move(art, xb, ctl.reference)
            worst = max(worst, abs(ctl.nominal_input - u0))
            if law == "tracking" and solver == "daqp":
                assert ctl.last.theta == pytest.approx(th, abs=1e-6)
            checked += 1
        # the law itself: U = Ū + K (X − X̄), X̄⁺ = A X̄ + B Ū (inside the tube: never clipped)
        assert not ctl.last.clipped and ctl.last.tube_excess == 0.0
        assert u == pytest.approx(ctl.nominal_input + float(art.K[0] @ (x - xb)), abs=1e-14)
        np.testing.assert_allclose(ctl.nominal_state, art.A @ xb + art.B[:, 0] * ctl.nominal_input, atol=1e-15)
    assert checked >= 15 and ctl.fallbacks <= 60
    print(f"{law}/{solver}: max |Ū − Ū_cvxpy| over {checked} states: {worst:.2e}, {ctl.fallbacks} fallbacks")
    assert worst < tol


@pytest.mark.parametrize("law", ["tracking", "paper"])
def test_fallback_is_the_previous_plans_tail_extended_by_the_terminal_law(base, law, monkeypatch):
    art = variant(base, law)
    r = 0.3
    ctl = TubeMPC(art, axis="x")
    ctl.reset([0.0, 0.0, 0.0], reference=r)
    solved = []
    solve = ctl.solver.solve
    monkeypatch.setattr(ctl.solver, "solve", lambda *a, **k: solved.append(solve(*a, **k)) or solved[-1])
    ctl.step([0.0, 0.0, 0.0])
    assert len(solved) == 1 and not ctl.last.fallback
    plan = solved[0].z.copy()  # the checked plan of step 0: the one solve it made, accepted
    theta = plan[art.N] if law == "tracking" else r
    xs = [ctl.nominal_state]
    failed = Solution(ok=False, status="iteration limit", iterations=1, solve_time=0.0, z=np.full(len(plan), np.nan))
    monkeypatch.setattr(ctl.solver, "solve", lambda *a, **k: failed)  # every later solve fails
    ubars = []
    for k in range(1, 400):
        xb = ctl.nominal_state
        U = ctl.step(xb + np.array([0.01, 0.0, 0.0]))
        assert ctl.last.fallback and ctl.fallbacks == k and np.isfinite(U)
        ubars.append(ctl.nominal_input)
        xs.append(ctl.nominal_state)
    # the first N−1 fallback moves are exactly the tail of the step-0 plan
    np.testing.assert_array_equal(ubars[: art.N - 1], plan[1 : art.N])
    # afterwards the terminal law K (X̄ − x̄_s) + ū_s with the plan's steady state θ
    ts = art.tracking
    xs_ss = ts.Mtheta[:3] * theta if law == "tracking" else np.array([r, 0.0, 0.0])
    us_ss = ts.Mtheta[3] * theta if law == "tracking" else 0.0
    for k in range(art.N, 60):
        assert ubars[k] == pytest.approx(float(art.K[0] @ (xs[k] - xs_ss)) + us_ss, abs=1e-12)
    # feasible by construction: the nominal stays in X̄, moves in Ū, and converges to the steady state
    X = np.array(xs)
    assert np.all(X >= art.x_lo - 1e-12) and np.all(X <= art.x_hi + 1e-12)
    assert np.all((np.array(ubars) >= art.u_lo - 1e-12) & (np.array(ubars) <= art.u_hi + 1e-12))
    assert abs(X[-1, 0] - xs_ss[0]) < 1e-3


def test_tracking_refuses_only_waypoints_outside_the_admissible_range(base, monkeypatch):
    art = variant(base, "tracking")
    lo, hi = art.waypoint_range
    ctl = TubeMPC(art, axis="x")
    ctl.reset([0.0, 0.0, 0.0], reference=0.2)
    with pytest.raises(ValueError, match="outside the admissible range") as refused:
        ctl.set_reference(hi + 1e-6)
    stated = re.search(r"admissible range \[(\S+), (\S+)\] m", str(refused.value))
    assert stated, refused.value  # the message names the range the waypoint must be in
    assert (float(stated[1]), float(stated[2])) == pytest.approx((lo, hi), abs=5e-5)
    assert (lo, hi) == pytest.approx((-0.2277, 1.3919), abs=1e-4)  # the paper design's range
    with pytest.raises(ValueError, match="admissible range"):
        ctl.set_reference(lo - 1e-6)
    with pytest.raises(ValueError, match="finite"):
        ctl.set_reference(float("nan"))
    assert ctl.reference == 0.2  # the previous waypoint is kept
    # acceptance is a closed-form test: set_reference never calls the solver
    monkeypatch.setattr(ctl.solver, "solve", lambda *a, **k: pytest.fail("set_reference solved a QP"))
    for r in (lo, hi, 0.5 * (lo + hi)):
        ctl.set_reference(r)
    monkeypatch.undo()
    u = [ctl.step(ctl.nominal_state) for _ in range(5)]
    assert not ctl.last.fallback and np.all(np.isfinite(u))
    with pytest.raises(ValueError, match="domain of attraction"):
        TubeMPC(art, axis="x").reset([1.38, 0.36, 0.139], reference=1.0)  # too fast toward the edge
    with pytest.raises(ValueError, match="axis 'z'"):
        TubeMPC(art, axis="z")
    with pytest.raises(ValueError, match="3 finite numbers"):
        ctl.step([0.0, np.inf, 0.0])
    with pytest.raises(RuntimeError, match="reset"):
        TubeMPC(art, axis="x").step([0.0, 0.0, 0.0])


def test_paper_law_refuses_far_waypoints_and_a_refusal_leaves_no_trace(base):
    """The paper law's trial solves run on the probe: after a refusal the controller continues exactly
    as if the waypoint had never been asked for."""
    art = variant(base, "paper")
    a, b = TubeMPC(art, axis="x"), TubeMPC(art, axis="x")
    for ctl in (a, b):
        ctl.reset([0.0, 0.0, 0.0], reference=0.0)
    steps_a, steps_b = [], []
    for k in range(40):
        if k == 10:
            with pytest.raises(ValueError, match="admissible range"):
                a.set_reference(float(art.x_hi[0]) + 1.0)  # outside X̄: refused before any solve
            with pytest.raises(ValueError, match="not reachable|not admissible"):
                a.set_reference(float(art.x_hi[0]) * 0.999)  # far: the probe's trial fails
        steps_a.append(a.step(a.nominal_state))
        steps_b.append(b.step(b.nominal_state))
        assert a.last.iterations == b.last.iterations
    assert steps_a == steps_b  # bit for bit


def test_all_169_jumps_are_accepted_and_far_jumps_converge_to_1_mm_in_30_s(base):
    """From rest at 13 interior points of the admissible range, every jump to every other point is
    accepted; with disturbances from W (vertices), the nominal state is within 1 mm of the waypoint
    after 30 s for the far jumps (more than half the range), and the flight stays in X and the tube."""
    art = variant(base, "tracking")
    pts = jump_grid(art)
    lo, hi = art.waypoint_range
    steps = int(round(30.0 / art.tau))
    V = art.W.vertices
    rng = np.random.default_rng(1)
    ctl = TubeMPC(art, axis="x")
    accepted = far = 0
    worst = 0.0
    for p in pts:
        for q in pts:
            x = np.array([p, 0.0, 0.0])
            ctl.reset(x, reference=float(p))
            ctl.set_reference(float(q))  # raises when refused
            accepted += 1
            if abs(q - p) < 0.5 * (hi - lo):
                continue
            far += 1
            for _ in range(steps):
                u = ctl.step(x)
                assert not ctl.last.clipped and not ctl.last.fallback
                x = art.A @ x + art.B[:, 0] * u + V[rng.integers(len(V))]
                assert art.X.contains(x, tol=1e-12)
            worst = max(worst, float(np.abs(ctl.nominal_state - [q, 0.0, 0.0]).max()))
    print(f"{accepted} jumps accepted, {far} far ones flown: worst nominal distance after 30 s {worst:.2e}")
    assert accepted == 169 and far >= 30
    assert worst < 1e-3


def test_no_admissible_waypoint_is_refused_beside_two_busy_processes(base):
    """Acceptance does not depend on load: the same 169 jumps with two CPU-bound processes running
    (the runtime's real-time limit is on, as deployed)."""
    art = variant(base, "tracking")
    art = dataclasses.replace(art, solver=dataclasses.replace(art.solver, time_limit=0.004))
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        pts = jump_grid(art)
        ctl = TubeMPC(art, axis="x")
        accepted = 0
        for p in pts:
            for q in pts:
                ctl.reset([p, 0.0, 0.0], reference=float(p))
                ctl.set_reference(float(q))  # a refusal raises ValueError
                accepted += ctl.reference == float(q)
                u = ctl.step([p, 0.0, 0.0])
                assert np.isfinite(u) and abs(u) <= float(art.U.h[0]) + 1e-12
    finally:
        for b in busy:
            b.kill()
            b.wait()
    assert accepted == len(pts) ** 2 == 169


def test_far_off_the_tube_the_input_is_clipped_and_the_excess_reported(base):
    art = variant(base, "tracking")
    ctl = TubeMPC(art, axis="x")
    ctl.reset([0.0, 0.0, 0.0], reference=0.0)
    u = ctl.step([0.0, 0.0, 0.0])
    assert not ctl.last.clipped and ctl.last.tube_excess == 0.0 and u == pytest.approx(0.0, abs=1e-9)
    u_max = float(art.U.h[0])
    for x, min_excess in (([1.6, 0.0, 0.0], 1.0), ([100.0, 0.0, 0.0], 99.0)):
        u = ctl.step(x)
        assert ctl.last.clipped and abs(u) == pytest.approx(u_max)
        assert ctl.last.tube_excess > min_excess  # metres outside Z's outer polytope (unit normals)


def test_daqp_warm_start_keeps_iterations_small_while_moving(base):
    """DAQP is warm-started from the previous active set: over a manoeuvre with far jumps the
    iterations per step are bounded, and in all about half those of cold starts on the same QPs
    (a second DAQP workspace, emptied before each of them; most steps take one iteration either way)."""
    art = variant(base, "tracking")
    ctl = TubeMPC(art, axis="x")
    ctl.reset([0.0, 0.0, 0.0], reference=0.0)
    cold, cold_its, solve = DaqpSolver(ctl.cqp, max_iter=art.solver.max_iter), [], ctl.solver.solve

    def warm_and_cold(f, lo, hi, time_limit=0.0):
        cold.reset()
        cold_its.append(cold.solve(f, lo, hi).iterations)
        return solve(f, lo, hi, time_limit)

    ctl.solver.solve = warm_and_cold
    its = []
    refs = {0: 1.3, 200: -0.2, 400: 0.8, 600: 0.0}
    for k, *_ in closed_loop(ctl, art, 800, refs, seed=3):
        its.append(ctl.last.iterations)
    its, cold_its = np.array(its), np.array(cold_its)
    print(f"DAQP iterations over a manoeuvre: median {np.median(its)}, p99 {np.percentile(its, 99)}, max {its.max()}, "
          f"total {its.sum()} (cold starts: {cold_its.sum()})")
    assert len(cold_its) == len(its) == 800
    assert np.median(its) <= 3 and its.max() <= 60
    assert its.sum() < 0.6 * cold_its.sum()


def test_the_tracking_domain_of_attraction_contains_the_paper_laws(base):
    """For a waypoint anywhere in the admissible range, reset succeeds wherever the paper law's does,
    and at many more states: the tracking law's domain does not depend on the waypoint."""
    rng = np.random.default_rng(7)
    track, paper_ = TubeMPC(variant(base, "tracking"), axis="x"), TubeMPC(variant(base, "paper"), axis="x")
    lo, hi = base.x_lo, base.x_hi
    n_track = n_paper = 0
    for x0 in rng.uniform(lo, hi, size=(300, 3)):
        r = float(rng.uniform(*base.waypoint_range))
        ok_p = ok_t = True
        try:
            paper_.reset(x0, reference=r)
        except ValueError:
            ok_p = False
        try:
            track.reset(x0, reference=r)
        except ValueError as err:
            assert "domain of attraction" in str(err)
            ok_t = False
        assert ok_t or not ok_p, x0  # never refused where the paper law starts
        n_track += ok_t
        n_paper += ok_p
    print(f"reset accepted at {n_track}/300 random states of X̄ (tracking) against {n_paper}/300 (paper law)")
    assert n_track > 1.2 * n_paper
