"""The online Tube-Based MPC law of one axis (Mayne, Seron & Raković 2005, law (6)).

Per step k, with the measured state X_k and the nominal state X̄_k:

1. the nominal QP of the artifact's law (:mod:`.condensed`) is solved at X̄_k:
   ``tracking`` (the default; Limon et al. 2010) with an artificial steady
   state θ and the terminal set Ω_t, or ``paper`` — QP (10) of the paper with
   the terminal set λ X̄f(0) ⊕ {X_r}, λ in closed form
   (:meth:`TubeDesign.terminal_lambda`); its first move is Ū_k;
2. the applied input is U_k = Ū_k + K (X_k − X̄_k), clipped to U (it lies in U
   whenever X_k − X̄_k ∈ Z, since Ū ⊕ K Z ⊆ U; ``last.clipped`` says when it
   did not, and ``last.tube_excess`` how far X_k − X̄_k lies outside Z's outer
   polytope — 0 inside);
3. the nominal state evolves on its own: X̄_{k+1} = A X̄_k + B Ū_k.

Never NaN, never unchecked: a solve counts only when the solver reports an
optimum and the whole plan, propagated exactly from X̄_k, lies in the
untightened sets (:meth:`CondensedQP.check`). Otherwise the step falls back to
the tail of the previous checked plan extended by the terminal law —
K (X̄_N − x̄_s) + ū_s with the plan's θ (tracking), K (X̄_N − X_r) (paper) —
feasible by invariance of the terminal set; it is flagged in
:attr:`TubeMPC.last` and counted in :attr:`TubeMPC.fallbacks`.

Waypoints. With the tracking law every waypoint r in the admissible range
[θ_lo, θ_hi] (steady states in λ_t (X̄ × Ū)) is accepted by a closed-form test
— no solve, so acceptance never depends on time or load — because the QP's
constraints do not depend on r: the nominal state then converges to r
(Limon et al. 2008, Theorem 1). ``reset(x0, r)`` solves once, untimed, and
refuses an x0 outside the N-step domain of attraction of Ω_t. With the paper
law ``set_reference`` runs an untimed trial solve on a probe copy of the QP,
so a refused waypoint leaves the controller exactly as it was.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.controller.condensed import CondensedQP, condense_design
from tbmpc_cli.controller.solvers import DaqpSolver, OsqpSolver, QPSolver, Solution

#: tolerance of the plan check (the QP is tightened by ``solver.margin`` ≫ this)
CHECK_TOL = 1e-12
#: the paper law refuses a waypoint whose λ(X_r) is not above this: no terminal set λ X̄f(0) ⊕ {X_r} left
LAMBDA_MIN = 1e-9


@dataclass(frozen=True)
class StepInfo:
    """Diagnostics of the last step (``TubeMPC.last``)."""

    status: str
    iterations: int
    solve_time: float  # seconds in the solver call
    step_time: float  # seconds for the whole step (QP + checks + feedback)
    fallback: bool
    #: λ of the paper law's terminal set (NaN for the tracking law)
    lam: float
    #: the artificial steady-state position θ of the plan (tracking; NaN for the paper law)
    theta: float
    #: U_k was outside U and clipped to it
    clipped: bool
    #: max_i (H_Z,i (X_k − X̄_k) − h_Z,i)⁺ over the rows (unit normals) of Z's outer polytope [state units]
    tube_excess: float


def make_solver(art: TubeDesign, qp: CondensedQP) -> QPSolver:
    """The solver named by ``art.solver.name`` for ``qp``."""
    s = art.solver
    if s.name == "osqp":
        return OsqpSolver(qp, eps=s.eps, max_iter=s.max_iter, rho=s.rho, sigma=s.sigma, alpha=s.alpha,
                          scaling=s.scaling, check_termination=s.check_termination)
    return DaqpSolver(qp, max_iter=s.max_iter)


class TubeMPC:
    """The runtime controller of one axis (module docstring)."""

    def __init__(self, art: TubeDesign, axis: str = "x"):
        if axis not in art.axes:
            raise ValueError(f"axis '{axis}' is not controlled by this artifact (axes: {', '.join(art.axes)})")
        self.art = art
        self.axis = axis
        self.law = art.law
        self.cqp = condense_design(art)
        self.solver = make_solver(art, self.cqp)
        # the paper law's trial solves run on a second copy, so that a refused waypoint leaves no trace
        self.probe = make_solver(art, self.cqp) if self.law == "paper" else None
        self._K = art.K[0].copy()
        self._B = art.B[:, 0].copy()
        self._A = art.A
        self._u_lo, self._u_hi = float(-art.U.h[1]), float(art.U.h[0])
        self._ZH, self._Zh = art.Z.H, art.Z.h
        self._PhiN, self._GamN = self.cqp.tail_prediction()
        self._x: np.ndarray | None = None
        self._u: float = float("nan")
        self._r = float("nan")
        self._lam = float("nan")
        # the reference-dependent parts of f and the bounds
        self._fr = np.zeros(self.cqp.nz)
        self._lo_r = self.cqp.b_lo0.copy()
        self._hi_r = self.cqp.b_hi0.copy()
        #: the last checked plan z (inputs, and θ for tracking), made at the nominal state of step ``_plan_k``
        self._plan: np.ndarray | None = None
        self._plan_k = -1
        self.fallbacks = 0
        self.steps = 0
        self.last: StepInfo | None = None

    # ------------------------------------------------------------------ state

    @property
    def nominal_state(self) -> np.ndarray:
        """X̄_k before ``step(x_k)``, X̄_{k+1} after it."""
        if self._x is None:
            raise RuntimeError("call reset(x0, reference=r) first")
        return self._x.copy()

    @property
    def nominal_input(self) -> float:
        """Ū_k: the nominal move used in the last step (NaN before the first step)."""
        return self._u

    @property
    def reference(self) -> float:
        return self._r

    @property
    def lam(self) -> float:
        """λ of the paper law's terminal set λ X̄f(0) ⊕ {X_r} (NaN for the tracking law)."""
        return self._lam

    @property
    def waypoint_range(self) -> tuple[float, float]:
        """Admissible waypoints of the law (:attr:`TubeDesign.waypoint_range`)."""
        return self.art.waypoint_range

    # ------------------------------------------------------------------ API

    def reset(self, x0, reference: float) -> None:
        """Start from the measured state: X̄_0 := x0, with the waypoint ``reference``. ValueError when
        the waypoint is not admissible or x0 lies outside the QP's N-step domain of attraction."""
        x0 = _state(x0)
        r = self._admissible(reference)
        self._x, self._u, self._plan, self._plan_k = None, float("nan"), None, -1
        self.fallbacks = 0
        self.steps = 0
        self.last = None
        self.solver.reset()
        if self.law == "tracking":
            self._set_terms(r, float("nan"))
            sol, ok = self._solve(self.solver, x0, 0.0)
            if not ok:
                raise ValueError(
                    f"state {np.round(x0, 4).tolist()} is outside the domain of attraction of the tracking law "
                    f"(no admissible plan of N = {self.art.N} steps into Ω_t; {sol.status})"
                )
            self._x = x0
            self._plan, self._plan_k = sol.z.copy(), 0
            return
        self._x = x0
        try:
            self._paper_reference(r)
        except ValueError:
            self._x = None
            raise

    def set_reference(self, r: float) -> None:
        """New waypoint r (position; X_r = [r, 0, 0]). ValueError when it is not admissible (the
        message names the admissible range); the previous waypoint is then kept."""
        if self._x is None:
            raise RuntimeError("call reset(x0, reference=r) first")
        r = self._admissible(r)
        if self.law == "tracking":
            self._set_terms(r, float("nan"))
        else:
            self._paper_reference(r)

    def step(self, x) -> float:
        """Measured state X_k (3,) -> applied input U_k = Ū_k + K (X_k − X̄_k) (clipped to U); advances X̄."""
        t0 = time.perf_counter()
        if self._x is None:
            raise RuntimeError("call reset(x0, reference=r) first")
        x = _state(x)
        xb = self._x
        sol, ok = self._solve(self.solver, xb, self.art.solver.time_limit)
        fallback = not ok
        if fallback:
            z = self._fallback_plan()
            self.fallbacks += 1
        else:
            z = sol.z
        self._plan, self._plan_k = z.copy(), self.steps
        ubar = float(z[0])
        e = x - xb
        U = ubar + float(self._K @ e)
        clipped = not (self._u_lo <= U <= self._u_hi)
        if clipped:
            U = min(max(U, self._u_lo), self._u_hi)
        excess = max(0.0, float((self._ZH @ e - self._Zh).max()))
        self._x = self._A @ xb + self._B * ubar
        self._u = ubar
        self.steps += 1
        self.last = StepInfo(
            status=sol.status, iterations=sol.iterations, solve_time=sol.solve_time,
            step_time=time.perf_counter() - t0, fallback=fallback, lam=self._lam,
            theta=float(z[self.art.N]) if self.law == "tracking" else float("nan"),
            clipped=clipped, tube_excess=excess,
        )
        return U

    # ------------------------------------------------------------------ internals

    def _admissible(self, r) -> float:
        if isinstance(r, bool) or not isinstance(r, (int, float, np.floating, np.integer)) or not np.isfinite(r):
            raise ValueError(f"reference must be a finite number (waypoint position), got {r!r}")
        r = float(r)
        lo, hi = self.waypoint_range
        if not lo <= r <= hi:
            what = ("steady states in λ_t (X̄ × Ū)" if self.law == "tracking" else "the tightened position range X̄")
            raise ValueError(f"waypoint {r:g} m is outside the admissible range [{lo:.4f}, {hi:.4f}] m ({what})")
        return r

    def _set_terms(self, r: float, lam: float) -> None:
        self._fr, self._lo_r, self._hi_r = self.cqp.reference_terms(r, 0.0 if np.isnan(lam) else lam)
        self._r, self._lam = r, lam

    def _solve(self, solver: QPSolver, x0: np.ndarray, time_limit: float) -> tuple[Solution, bool]:
        """Solve at X̄_0 = x0 for the current reference; the solution and whether it is accepted
        (the solver's optimum, and the plan inside the untightened sets)."""
        q = self.cqp
        lo, hi = q.bounds(x0, self._lo_r, self._hi_r)
        sol = solver.solve(q.F @ x0 + self._fr, lo, hi, time_limit)
        return sol, sol.ok and q.check(sol.z, lo, hi, CHECK_TOL)

    def _paper_reference(self, r: float) -> None:
        """The paper law's waypoint change: λ(X_r) in closed form, then a trial solve on the probe."""
        lam = self.art.terminal_lambda(np.array([r, 0.0, 0.0]))
        if not lam > LAMBDA_MIN:
            raise ValueError(f"waypoint {r:g} m is not admissible: λ(X_r) = {lam:.3g} leaves no terminal set")
        saved = (self._fr, self._lo_r, self._hi_r, self._r, self._lam)
        self._set_terms(r, lam)
        assert self.probe is not None and self._x is not None
        self.probe.reset()
        sol, ok = self._solve(self.probe, self._x, 0.0)
        if not ok:
            self._fr, self._lo_r, self._hi_r, self._r, self._lam = saved
            raise ValueError(
                f"waypoint {r:g} m is not reachable from the current nominal state "
                f"{np.round(self._x, 4).tolist()} within N = {self.art.N} steps under the paper law ({sol.status}); "
                "choose a closer waypoint, or use controller.law: tracking"
            )
        self._plan, self._plan_k = sol.z.copy(), self.steps

    def _fallback_plan(self) -> np.ndarray:
        """The last checked plan from the current nominal state: as it is when it was made at this
        state, else shifted by one step and extended by the terminal law (module docstring)."""
        plan = self._plan
        assert plan is not None  # reset() always leaves a checked plan
        if self._plan_k == self.steps:
            return plan
        N = self.art.N
        tail = plan[1:N]
        xN = self._PhiN @ self._x + self._GamN @ tail  # X̄ after the N − 1 tail moves
        z = plan.copy()
        z[: N - 1] = tail
        z[N - 1] = self.cqp.terminal_input(plan, xN, self._K, self._r)
        return z


def _state(x) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("state must be 3 numbers [position, velocity, tilt]") from None
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ValueError(f"state must be 3 finite numbers [position, velocity, tilt], got {x!r}")
    return arr
