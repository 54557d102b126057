"""QP (10) of the paper as one sparse OSQP problem, built once and updated per step.

For the nominal state X̄_k and a waypoint X_r = [r, 0, 0] (U_r = 0, the
translated problem of §3 of the paper):

    minimise   Σ_{i=1}^{N−1} ‖X̄_i − X_r‖²_Q + Σ_{i=0}^{N−1} ‖Ū_i‖²_R + ‖X̄_N − X_r‖²_P
    subject to X̄_{i+1} = A X̄_i + B Ū_i,  i = 0..N−1,   X̄_0 = X̄_k,
               X̄_i ∈ X̄, i = 1..N−1,   Ū_i ∈ Ū, i = 0..N−1,
               X̄_N ∈ λ X̄f(0) ⊕ {X_r}   i.e.   H_f (X̄_N − X_r) ≤ λ h_f,

(the i = 0 state term is constant and dropped). The decision vector is
z = [X̄_1, …, X̄_N, Ū_0, …, Ū_{N−1}] (4N entries) and the constraints
l ≤ A_c z ≤ u stack the dynamics as equalities (the first block carries
A X̄_k), box rows for X̄ and Ū, and the rows of H_f. Only the vectors change
online: ``l``/``u`` of the first dynamics block each step, ``q`` and the
terminal bounds when the reference changes — so OSQP factorises the KKT
matrix once (Stellato et al., "OSQP: an operator splitting solver for
quadratic programs", Math. Prog. Comp. 2020) and warm starts from the last
iterate. All sets are tightened by ``margin`` inside the QP so that a
solution meeting OSQP's tolerance lies in the true sets.

Cost in OSQP form ½ zᵀ P_qp z + qᵀ z with P_qp = 2 blkdiag(Q, …, Q, P, R, …, R)
and q = −2 [Q X_r, …, Q X_r, P X_r, 0, …, 0].
"""

from __future__ import annotations

import contextlib
from typing import Iterator

import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from tbmpc_cli.controller.artifact import ControllerArtifact

#: OSQP's status value for "solved" (osqp.SolverStatus.OSQP_SOLVED)
SOLVED = 1


@dataclass
class QPSolution:
    """One solve: OSQP status, iterations, the solver's own solve time, and the plan."""

    status: str
    status_val: int
    iterations: int
    solve_time: float
    u: np.ndarray  # (N,) Ū_0..Ū_{N−1}
    x: np.ndarray  # (N, 3) X̄_1..X̄_N as returned by the solver

    @property
    def solved(self) -> bool:
        return self.status_val == SOLVED


class NominalQP:
    """QP (10) for one axis: ``set_reference(x_r, lam)`` then ``solve(x0)`` per step."""

    def __init__(self, art: ControllerArtifact):
        self.art = art
        N, m = art.N, art.solver.margin
        A, B, Q, P, R = art.A, art.B, art.Q, art.P, art.R
        self.N = N
        self.nx = 3 * N
        self.n = 4 * N
        Hf = art.Xf0.H
        self.Hf, self.hf = Hf, art.Xf0.h
        self.n_term = Hf.shape[0]
        # cost
        self.P_qp = sp.block_diag(
            [sp.kron(sp.eye(N - 1), 2 * Q) if N > 1 else None, 2 * P, sp.kron(sp.eye(N), 2 * R)], format="csc"
        )
        # constraints: dynamics, X̄ on i = 1..N−1, Ū on i = 0..N−1, terminal
        dyn = sp.hstack([sp.eye(self.nx) - sp.kron(sp.eye(N, k=-1), A), -sp.kron(sp.eye(N), B)])
        xbox = sp.hstack([sp.eye(3 * (N - 1)), sp.csc_matrix((3 * (N - 1), 3 + N))])
        ubox = sp.hstack([sp.csc_matrix((N, self.nx)), sp.eye(N)])
        term = sp.hstack([sp.csc_matrix((self.n_term, 3 * (N - 1))), sp.csc_matrix(Hf), sp.csc_matrix((self.n_term, N))])
        self.A_qp = sp.vstack([dyn, xbox, ubox, term], format="csc")
        self.i_xbox = self.nx
        self.i_ubox = self.i_xbox + 3 * (N - 1)
        self.i_term = self.i_ubox + N
        self.m = self.i_term + self.n_term
        self.l = np.concatenate([
            np.zeros(self.nx),
            np.tile(art.x_lo + m, N - 1),
            np.full(N, art.u_lo + m),
            np.full(self.n_term, -np.inf),
        ])
        self.u = np.concatenate([
            np.zeros(self.nx),
            np.tile(art.x_hi - m, N - 1),
            np.full(N, art.u_hi - m),
            self.hf - m,
        ])
        self.q = np.zeros(self.n)
        self.A_model = A
        self.solver = osqp.OSQP()
        self.solver.setup(self.P_qp, self.q, self.A_qp, self.l, self.u, **art.solver.osqp())
        # OSQP's own representation of ±inf, so that the bound vectors can go to the C extension as they are
        inf = float(self.solver.constant("OSQP_INFTY"))
        np.clip(self.l, -inf, inf, out=self.l)
        np.clip(self.u, -inf, inf, out=self.u)
        # the extension object behind osqp.OSQP (osqp >= 1.0): calling it directly saves ~12 µs per step
        # of Python-level bookkeeping (derivative caches, result namespaces); public API otherwise
        #: a solve happened since the last cold start (its solution can warm-start another QP)
        self.has_solution = False
        self._ext = getattr(self.solver, "_solver", None)
        if not all(hasattr(self._ext, a) for a in ("update_data_vec", "solve", "info", "solution")):
            self._ext = None

    # ------------------------------------------------------------------ vectors

    def reference_vectors(self, x_r: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray]:
        """q and the terminal upper bounds λ h_f + H_f X_r − margin for a reference."""
        N, art = self.N, self.art
        q = np.concatenate([np.tile(-2 * art.Q @ x_r, N - 1), -2 * art.P @ x_r, np.zeros(N)])
        return q, lam * self.hf + self.Hf @ x_r - art.solver.margin

    @contextlib.contextmanager
    def untimed(self) -> Iterator[None]:
        """Solve without OSQP's wall-clock limit inside the block (initialisation is not on the
        real-time path: a cold start must not be refused because the machine is busy)."""
        limit = self.art.solver.osqp()["time_limit"]
        self.solver.update_settings(time_limit=1e10)
        try:
            yield
        finally:
            self.solver.update_settings(time_limit=limit)

    def set_reference(self, x_r: np.ndarray, lam: float) -> None:
        self.q, self.u[self.i_term :] = self.reference_vectors(x_r, lam)
        self.solver.update(q=self.q)

    def cold(self) -> None:
        """Start the next solve from the zero iterate (a new control phase: nothing carries over)."""
        self.solver.warm_start(x=np.zeros(self.n), y=np.zeros(self.m))
        self.has_solution = False

    def start_from(self, other: "NominalQP") -> None:
        """Start the next solve from ``other``'s last solution (zeros when it has none): a trial
        on this QP is then a function of ``other``'s history alone."""
        if not other.has_solution:
            self.cold()
            return
        sol = (other._ext or other.solver).solution
        self.solver.warm_start(x=np.asarray(sol.x, dtype=float), y=np.asarray(sol.y, dtype=float))

    def solve(self, x0: np.ndarray) -> QPSolution:
        """Solve QP (10) at X̄_0 = x0, warm-started from OSQP's last iterate."""
        b = self.A_model @ x0
        self.l[:3] = b
        self.u[:3] = b
        ext = self._ext
        if ext is not None:
            ext.update_data_vec(q=None, l=self.l, u=self.u)
            t = time.perf_counter()
            ext.solve()
            dt = time.perf_counter() - t
            info = ext.info
            z = np.array(ext.solution.x)
        else:
            self.solver.update(l=self.l, u=self.u)
            t = time.perf_counter()
            res = self.solver.solve(raise_error=False)
            dt = time.perf_counter() - t
            info = res.info
            z = np.full(self.n, np.nan) if res.x is None else np.asarray(res.x, dtype=float)
        self.has_solution = True
        return QPSolution(
            status=str(info.status),
            status_val=int(info.status_val),
            iterations=int(info.iter),
            solve_time=dt,
            u=z[self.nx :],
            x=z[: self.nx].reshape(self.N, 3),
        )

    def codegen(self, folder: str, prefix: str) -> None:
        """OSQP's embedded C code of this problem (vectors mode: q, l, u updatable)."""
        self.solver.codegen(folder, prefix=prefix, parameters="vectors", force_rewrite=True)
