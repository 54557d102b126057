"""QP solvers for the condensed nominal QP (:mod:`.condensed`), behind one small interface.

* ``daqp`` (the default) — DAQP, a dual active-set method with recursive LDLᵀ
  updates (Arnström, Bemporad & Axehill, IEEE TAC 67(8), 2022). It solves the
  QP exactly (up to round-off) in a finite number of active-set changes, and
  warm starts from the previous solve's active set: in a steady manoeuvre the
  active set changes by a few constraints per step. H is factorised once in
  ``setup``; per step only f and the bounds change (``Model.update`` re-forms
  the dual's vectors, O(m·n)). The same C library is vendored into the
  generated C code (:mod:`.codegen`), whose solve gives DAQP its rows in tiers:
  it reaches the same optimum by its own path (its iteration counts are its own).
* ``osqp`` — OSQP, ADMM (Stellato et al., Math. Prog. Comp. 2020), on the same
  condensed QP, kept selectable for comparison (``controller.solver: osqp``):
  ρ adapted (with ρ fixed, 902 of the 3000 steps of benchmarks/controller.py's
  tracking-law manoeuvre hit the iteration cap, against 16 adapted), no polishing,
  warm-started from its last iterate;
  its answers meet ``eps`` rather than being exact, and its iteration count
  grows while the nominal state moves. Python only: the C code is DAQP's.

``solve(f, lo, hi)`` returns a :class:`Solution`; ``ok`` only when the solver
reports an optimal solution.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from tbmpc_cli.controller.condensed import INF, CondensedQP


@dataclass
class Solution:
    ok: bool
    status: str
    iterations: int
    solve_time: float  # seconds inside the solver call
    z: np.ndarray


class QPSolver(Protocol):
    def solve(self, f: np.ndarray, lo: np.ndarray, hi: np.ndarray, time_limit: float = 0.0) -> Solution: ...

    def reset(self) -> None: ...


#: DAQP's primal and dual tolerances, of the runtime and of the generated C code (:mod:`.codegen`)
DAQP_PRIMAL_TOL = 1e-9
DAQP_DUAL_TOL = 1e-12

_DAQP_STATUS = {1: "solved", 2: "solved (soft)", -1: "infeasible", -2: "cycling", -3: "unbounded",
                -4: "iteration limit", -5: "nonconvex", -6: "initial working set overdetermined",
                -7: "time limit reached"}


class DaqpSolver:
    """DAQP's persistent workspace (``daqp.Model``): set up once (H factorised), updated per step."""

    def __init__(self, qp: CondensedQP, *, max_iter: int):
        import daqp  # deferred: importing the controller package stays cheap

        self._qp = qp
        self._settings = {"iter_limit": int(max_iter), "primal_tol": DAQP_PRIMAL_TOL, "dual_tol": DAQP_DUAL_TOL}
        self._model = daqp.Model()
        self._model.settings = self._settings
        lo = np.clip(qp.b_lo0, -INF, INF)
        hi = np.clip(qp.b_hi0, -INF, INF)
        flag, _ = self._model.setup(qp.H, np.zeros(qp.nz), qp.G, hi, lo, np.zeros(qp.m, dtype=np.intc))
        if flag < 0:
            raise ValueError(f"DAQP setup failed (exit flag {flag}): H is not positive definite")
        self._zero_sense = np.zeros(qp.m, dtype=np.intc)
        self._cold = True

    def reset(self) -> None:
        """The next solve starts from the empty working set (a cold start): an all-zero ``sense`` is
        passed with its update; H's factorisation is kept (no new setup, no allocation)."""
        self._cold = True

    def solve(self, f: np.ndarray, lo: np.ndarray, hi: np.ndarray, time_limit: float = 0.0) -> Solution:
        m = self._model
        if time_limit != self._settings.get("time_limit", 0.0):
            self._settings["time_limit"] = time_limit
            m.settings = {"time_limit": time_limit}
        if self._cold:
            m.update(f=f, bupper=hi, blower=lo, sense=self._zero_sense)
            self._cold = False
        else:
            m.update(f=f, bupper=hi, blower=lo)
        t = time.perf_counter()
        z, _, flag, info = m.solve()
        dt = time.perf_counter() - t
        return Solution(ok=flag in (1, 2), status=_DAQP_STATUS.get(int(flag)) or f"exit flag {flag}",
                        iterations=int(info["iterations"]), solve_time=dt, z=z)


class OsqpSolver:
    """OSQP on the condensed QP: constraints [I_ms 0; G] z ∈ [lo, hi], P = H (upper triangle)."""

    def __init__(self, qp: CondensedQP, *, eps: float, max_iter: int, rho: float, sigma: float, alpha: float,
                 scaling: int, check_termination: int):
        import osqp
        import scipy.sparse as sp

        self._qp = qp
        A = np.vstack([np.hstack([np.eye(qp.ms), np.zeros((qp.ms, qp.nz - qp.ms))]), qp.G])
        self._P = sp.triu(sp.csc_matrix(qp.H), format="csc")
        self._A = sp.csc_matrix(A)
        self._kw = dict(eps_abs=eps, eps_rel=eps, max_iter=max_iter, rho=rho, sigma=sigma, alpha=alpha,
                        scaling=scaling, check_termination=check_termination, adaptive_rho=True,
                        polishing=False, warm_starting=True, verbose=False)
        self._osqp = osqp
        self._time_limit = 0.0
        self.reset()

    def reset(self) -> None:
        qp = self._qp
        self._solver = self._osqp.OSQP()
        self._solver.setup(self._P, np.zeros(qp.nz), self._A, np.clip(qp.b_lo0, -INF, INF),
                           np.clip(qp.b_hi0, -INF, INF), time_limit=1e10, **self._kw)
        self._time_limit = 0.0

    def solve(self, f: np.ndarray, lo: np.ndarray, hi: np.ndarray, time_limit: float = 0.0) -> Solution:
        s = self._solver
        if time_limit != self._time_limit:
            s.update_settings(time_limit=time_limit if time_limit > 0 else 1e10)
            self._time_limit = time_limit
        s.update(q=f, l=lo, u=hi)
        t = time.perf_counter()
        res = s.solve(raise_error=False)
        dt = time.perf_counter() - t
        info = res.info
        ok = int(info.status_val) == 1  # OSQP_SOLVED
        z = np.full(self._qp.nz, np.nan) if res.x is None else np.asarray(res.x, dtype=float)
        return Solution(ok=ok, status=str(info.status), iterations=int(info.iter), solve_time=dt, z=z)
