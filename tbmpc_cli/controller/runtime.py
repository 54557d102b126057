"""The online Tube-Based MPC law (DESIGN.md §2–3; Mayne, Seron & Raković 2005, law (6)).

Per step k, with the measured state X_k:

1. QP (10) is solved at the nominal state X̄_k for the waypoint X_r = [r, 0, 0]
   with the terminal set λ X̄f(0) ⊕ {X_r}, λ in closed form
   (:meth:`ControllerArtifact.terminal_lambda`); its first move is Ū_k.
2. The applied input is U_k = Ū_k + K (X_k − X̄_k).
3. The nominal state evolves on its own: X̄_{k+1} = A X̄_k + B Ū_k.

Never NaN, never unchecked: a solve counts only when OSQP reports "solved"
and the whole plan, propagated exactly through the model from X̄_k, stays in
X̄ (i = 1..N−1), Ū (i = 0..N−1) and the terminal set. Otherwise the step falls
back to the tail of the previous (checked) plan extended by the terminal law
Ū = K (X̄_N − X_r) — feasible by construction, since λ X̄f(0) ⊕ {X_r} is
invariant under A_K about the equilibrium X_r and inside X̄, with K λ X̄f(0)
⊆ Ū — flags it in :attr:`TubeMPC.last` and counts it in :attr:`TubeMPC.fallbacks`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tbmpc_cli.controller.artifact import ControllerArtifact, load_controller
from tbmpc_cli.controller.qp import NominalQP, QPSolution

#: tolerance of the plan check (the QP is tightened by ``solver.margin`` ≫ this)
CHECK_TOL = 1e-12


@dataclass(frozen=True)
class StepInfo:
    """Diagnostics of the last solve (``TubeMPC.last``)."""

    status: str
    iterations: int
    solve_time: float  # seconds in OSQP's solve
    step_time: float  # seconds for the whole step (QP + λ + checks + feedback)
    fallback: bool
    lam: float


class _Plan:
    """A checked nominal plan: inputs Ū_0..Ū_{N−1} for the reference ``x_r``, made at the
    nominal state of step ``k`` (before that step's move)."""

    __slots__ = ("u", "x_r", "k")

    def __init__(self, u: np.ndarray, x_r: np.ndarray, k: int):
        self.u = u
        self.x_r = x_r
        self.k = k


class TubeMPC:
    """The runtime controller of one axis (DESIGN.md §2)."""

    def __init__(self, art: ControllerArtifact, axis: str = "x"):
        if axis not in art.axes:
            raise ValueError(f"axis '{axis}' is not controlled by this artifact (axes: {', '.join(art.axes)})")
        self.art = art
        self.axis = axis
        self.qp = NominalQP(art)
        # trial solves of set_reference run on a second copy of QP (10), warm-started from the
        # main one's last solution, so that a refused waypoint leaves the controller exactly as it
        # was (and a replayed nominal trajectory, which never sees the refusals, is bit-identical)
        self.probe = NominalQP(art)
        N = art.N
        # prediction matrices for the exact plan check: X̄_{1..N} = Φ X̄_0 + Γ Ū
        Phi = np.zeros((3 * N, 3))
        Gam = np.zeros((3 * N, N))
        Ai = np.eye(3)
        powers = [Ai]
        for i in range(N):
            Ai = art.A @ Ai
            powers.append(Ai)
            Phi[3 * i : 3 * i + 3] = Ai
            for j in range(i + 1):
                Gam[3 * i : 3 * i + 3, j] = (powers[i - j] @ art.B)[:, 0]
        self._Phi, self._Gam = Phi, Gam
        # the plan check compares v = [X̄_1..X̄_{N−1}, Ū_0..Ū_{N−1}] with these bounds in one go
        self._v = np.empty(4 * N - 3)
        self._v_lo = np.concatenate([np.tile(art.x_lo, N - 1), np.full(N, art.u_lo)]) - CHECK_TOL
        self._v_hi = np.concatenate([np.tile(art.x_hi, N - 1), np.full(N, art.u_hi)]) + CHECK_TOL
        self._K = art.K[0].copy()
        self._B = art.B[:, 0].copy()
        self._x: np.ndarray | None = None
        self._u: float = float("nan")
        self._plan: _Plan | None = None
        self._x_r = np.zeros(3)
        self._lam = float("nan")
        self.fallbacks = 0
        self.steps = 0
        self.last: StepInfo | None = None

    @classmethod
    def from_artifact(cls, path: str | Path, axis: str = "x") -> "TubeMPC":
        """One controller per axis from ``controller.json`` (refuses a bad file with ControllerError)."""
        return cls(load_controller(path), axis=axis)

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
        return float(self._x_r[0])

    @property
    def lam(self) -> float:
        """λ of the current terminal set λ X̄f(0) ⊕ {X_r}."""
        return self._lam

    # ------------------------------------------------------------------ API

    def reset(self, x0, reference: float) -> None:
        """Start from the measured state: X̄_0 := x0. ValueError when QP (10) is infeasible from x0
        for this waypoint (or the waypoint is not admissible)."""
        x0 = _state(x0)
        self._x = x0
        self._u = float("nan")
        self._plan = None
        self.fallbacks = 0
        self.steps = 0
        self.last = None
        self._x_r = np.full(3, np.nan)
        self.qp.cold()
        try:
            with self.probe.untimed():  # initialisation: not bounded by the real-time limit
                self.set_reference(reference)
        except ValueError:
            self._x = None
            raise

    def set_reference(self, r: float) -> None:
        """New waypoint X_r = [r, 0, 0]. ValueError when X_r ∉ X̄, λ(X_r) ≤ 0, or QP (10)
        is not solvable from the current nominal state (waypoints must be close enough,
        as in the paper's flights); the previous reference is then kept."""
        if self._x is None:
            raise RuntimeError("call reset(x0, reference=r) first")
        if isinstance(r, bool) or not isinstance(r, (int, float, np.floating, np.integer)) or not np.isfinite(r):
            raise ValueError(f"reference must be a finite number (waypoint position), got {r!r}")
        x_r = np.array([float(r), 0.0, 0.0])
        art = self.art
        if np.any(x_r < art.x_lo) or np.any(x_r > art.x_hi):
            raise ValueError(
                f"waypoint {r:g} is outside the tightened position range X̄ "
                f"[{art.x_lo[0]:g}, {art.x_hi[0]:g}] m; it is not admissible"
            )
        lam = art.terminal_lambda(x_r)
        if not lam > 1e-9:
            raise ValueError(f"waypoint {r:g} is not admissible: λ(X_r) = {lam:.3g} leaves no terminal set")
        self.probe.set_reference(x_r, lam)
        self.probe.start_from(self.qp)
        sol = self.probe.solve(self._x)
        u = self._checked(sol, x_r, lam)
        if u is None:
            raise ValueError(
                f"waypoint {r:g} is not reachable from the current nominal state "
                f"{np.round(self._x, 4).tolist()} within N = {art.N} steps (QP (10): {sol.status}); "
                "choose a closer waypoint"
            )
        self.qp.set_reference(x_r, lam)
        self.qp.start_from(self.probe)  # the accepted plan warm-starts the next step (not a cold start)
        self._x_r, self._lam = x_r, lam
        self._plan = _Plan(u, x_r, self.steps)

    def step(self, x) -> float:
        """Measured state X_k (3,) -> applied input U_k = Ū_k + K (X_k − X̄_k); advances X̄."""
        t0 = time.perf_counter()
        if self._x is None:
            raise RuntimeError("call reset(x0, reference=r) first")
        x = _state(x)
        xb = self._x
        sol = self.qp.solve(xb)
        u = self._checked(sol, self._x_r, self._lam)
        fallback = u is None
        if fallback:
            u = self._fallback_plan()
            self.fallbacks += 1
        else:
            self._plan = _Plan(u, self._x_r, self.steps)
        ubar = float(u[0])
        U = ubar + float(self._K @ (x - xb))
        self._x = self.art.A @ xb + self._B * ubar
        self._u = ubar
        self.steps += 1
        self.last = StepInfo(
            status=sol.status,
            iterations=sol.iterations,
            solve_time=sol.solve_time,
            step_time=time.perf_counter() - t0,
            fallback=fallback,
            lam=self._lam,
        )
        return U

    # ------------------------------------------------------------------ internals

    def _checked(self, sol: QPSolution, x_r: np.ndarray, lam: float) -> np.ndarray | None:
        """The plan's inputs if OSQP solved and the plan, propagated exactly from X̄_k, is feasible
        (X̄_i ∈ X̄ for i = 1..N−1, Ū_i ∈ Ū, X̄_N ∈ λ X̄f(0) ⊕ {X_r}); NaN fails every comparison."""
        if not sol.solved:
            return None
        u = sol.u
        X = self._Phi @ self._x
        X += self._Gam @ u
        n = 3 * (self.art.N - 1)
        v = self._v
        v[:n] = X[:n]
        v[n:] = u
        if not (np.all(v >= self._v_lo) and np.all(v <= self._v_hi)):
            return None
        if not np.all(self.qp.Hf @ (X[n:] - x_r) <= lam * self.qp.hf + CHECK_TOL):
            return None
        return u.copy()

    def _fallback_plan(self) -> np.ndarray:
        """The last checked plan from the current nominal state: as it is when it was made at this
        state (set_reference), else shifted by one step and extended by the terminal law K (X̄_N − X_r)."""
        plan = self._plan
        assert plan is not None  # reset() always leaves a checked plan
        if plan.k == self.steps:
            return plan.u
        tail = plan.u[1:]
        # X̄_N of the shifted plan from the current nominal state: the state after N−1 tail moves,
        # then one more move by the terminal law
        N = self.art.N
        if N > 1:
            xN = self._Phi[3 * (N - 2) : 3 * (N - 1)] @ self._x + self._Gam[3 * (N - 2) : 3 * (N - 1), : N - 1] @ tail
        else:
            xN = self._x
        u_new = np.concatenate([tail, [float(self._K @ (xN - plan.x_r))]])
        self._plan = _Plan(u_new, plan.x_r, self.steps)
        return u_new


def _state(x) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("state must be 3 numbers [position, velocity, tilt]") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"state must be 3 finite numbers [position, velocity, tilt], got {x!r}")
    return arr
