"""Shared set-ups of the controller tests (plain functions; the shared fixtures are in tests/conftest.py):
the paper's system designed with the real invariant-set engine, turned into a controller artifact."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np

import paper
from tbmpc_cli.core.config import Config, load_config
from tbmpc_cli.stages.export import design_for_config
from tbmpc_cli.core.model import LinearModel
from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.sets.design import design_sets
from tbmpc_cli.core.polytope import Polytope

ROOT = Path(__file__).resolve().parents[1]
W_SCALE = 0.7


def paper_config() -> Config:
    return load_config(ROOT / paper.CONFIG)


@functools.lru_cache(maxsize=None)
def paper_design() -> TubeDesign:
    """The paper's A, B, K, Q, R with a data-like W: the hull of a residual-like cloud, scaled
    (0.7) so that the tube is about the paper's (X̄ ≈ {|v| ≤ 0.3, |φ| ≤ 0.1}, Ū ≈ 0.28)."""
    model = LinearModel(tau=paper.TAU, A=paper.A, B=paper.B)
    W = Polytope.from_points(W_SCALE * paper.residual_cloud(n=400))
    cfg = paper_config()
    return design_sets(model, W, cfg.controller, cfg.constraints, cfg.sets)


def paper_controller() -> TubeDesign:
    """A fresh artifact each call (tests may replace fields)."""
    return design_for_config(paper_design(), paper_config())


def law_controller(law: str = "tracking", **solver) -> TubeDesign:
    """A fresh artifact flying ``law``, its solver without the wall-clock limit (the tests and the
    benchmark measure the solve, not the limit, and must not depend on the load; the C code has no
    clock) and with the other ``solver`` settings given (``name="osqp"``, ``max_iter=6``, …)."""
    art = paper_controller()
    art.law = law
    art.solver = dataclasses.replace(art.solver, **{"time_limit": 0.0, **solver})
    return art


def adversary(art: TubeDesign, x_next: np.ndarray) -> np.ndarray:
    """The vertex of W that pushes the next state x_next hardest toward its closest face of X
    (by relative slack)."""
    Hx, hx, V = art.X.H, art.X.h, art.W.vertices
    i = int(np.argmin((hx - Hx @ x_next) / hx))
    return V[np.argmax(V @ Hx[i])]


def qp10_problem(a: TubeDesign, x0: np.ndarray, r: float):
    """QP (10) for waypoint r written from the paper with cvxpy, independently of the runtime's
    matrices, with the runtime's tightening margin: (problem, U). The tests solve it with Clarabel as a reference; the benchmark
    re-builds and solves it every step as the baseline."""
    import cvxpy as cp

    N = a.N
    x_r = np.array([r, 0.0, 0.0])
    lam = a.terminal_lambda(x_r)
    X = cp.Variable((N + 1, 3))
    U = cp.Variable(N)
    cost = sum(cp.quad_form(X[i] - x_r, a.Q) + a.R[0, 0] * cp.square(U[i]) for i in range(N))
    cost += cp.quad_form(X[N] - x_r, a.P)
    cons = [X[0] == x0]
    cons += [X[i + 1] == a.A @ X[i] + a.B[:, 0] * U[i] for i in range(N)]
    m = a.solver.margin  # the runtime tightens every set by this margin
    cons += [X[1:N] <= np.tile(a.x_hi - m, (N - 1, 1)), X[1:N] >= np.tile(a.x_lo + m, (N - 1, 1))]
    cons += [U <= a.u_hi - m, U >= a.u_lo + m]
    cons += [a.Xf0.H @ (X[N] - x_r) <= lam * a.Xf0.h - m]
    return cp.Problem(cp.Minimize(cost), cons), U


def tracking_problem(a: TubeDesign, x0: np.ndarray, r: float):
    """The tracking law's QP (Limon et al. 2010) written from the paper with cvxpy, independently of
    the runtime's condensed matrices: (problem, U, θ). Artificial steady state (x_s, u_s) = M_θ θ,
    offset cost T (θ − r)², terminal constraint (X_N, θ) ∈ Ω_t."""
    import cvxpy as cp

    N, ts = a.N, a.tracking
    X = cp.Variable((N + 1, 3))
    U = cp.Variable(N)
    th = cp.Variable()
    xs, us = ts.Mtheta[:3] * th, ts.Mtheta[3] * th
    cost = sum(cp.quad_form(X[i] - xs, a.Q) + a.R[0, 0] * cp.square(U[i] - us) for i in range(N))
    cost += cp.quad_form(X[N] - xs, a.P) + a.T * cp.square(th - r)
    cons = [X[0] == x0]
    cons += [X[i + 1] == a.A @ X[i] + a.B[:, 0] * U[i] for i in range(N)]
    m = a.solver.margin  # the runtime tightens every set by this margin
    cons += [X[1:N] <= np.tile(a.x_hi - m, (N - 1, 1)), X[1:N] >= np.tile(a.x_lo + m, (N - 1, 1))]
    cons += [U <= a.u_hi - m, U >= a.u_lo + m]
    cons += [ts.omega.H[:, :3] @ X[N] + ts.omega.H[:, 3] * th <= ts.omega.h - m]
    return cp.Problem(cp.Minimize(cost), cons), U, th
