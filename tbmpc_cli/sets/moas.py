"""Maximal output admissible set (MOAS) of x⁺ = A_K x under C x <= c.

E. G. Gilbert and K. T. Tan, "Linear systems with state and control
constraints: the theory and application of maximal output admissible sets",
IEEE TAC 36(9), 1991, Algorithm 3.2:

    O_t = {x | C A_K^k x <= c, k = 0..t};
    t* = the smallest t with O_t = O_{t+1}, decided by one LP per row i:
    max_{x ∈ O_t} C_i A_K^{t+1} x <= c_i  for every i  ⇒  O_∞ = O_t.

Row pruning: a row of C A_K^{t+1} whose maximum over O_t already satisfies the
bound is implied by O_t and is not added; only violated rows are. The result
is finished with LP redundancy removal. For the terminal set of the paper,
X̄f(0) = O_∞ with C = [H_X̄; H_Ū K], c = [h_X̄; h_Ū].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from tbmpc_cli.core.errors import SetsError
from tbmpc_cli.core.polytope import Polytope


@dataclass
class MOAS:
    set: Polytope
    #: determination index t*: O_∞ = O_{t*}
    index: int
    #: rows before redundancy removal
    rows_before: int


def moas(AK: np.ndarray, C: np.ndarray, c: np.ndarray, *, max_iter: int = 500, tol: float = 1e-9) -> MOAS:
    """Gilbert & Tan 1991 (module docstring). Needs A_K Schur and 0 in the interior of {C x <= c}
    for finite determination; raises :class:`SetsError` beyond ``max_iter``."""
    AK = np.asarray(AK, dtype=float)
    C = np.atleast_2d(np.asarray(C, dtype=float))
    c = np.asarray(c, dtype=float).ravel()
    n = AK.shape[0]
    if np.any(c <= 0):
        raise SetsError("MOAS: the constraints {C x <= c} must contain the origin in their interior (c > 0)")
    rows, bounds = [C], [c]
    At = AK.copy()  # A_K^(t+1)
    for t in range(max_iter + 1):
        Ht, ht = np.vstack(rows), np.concatenate(bounds)
        cand = C @ At
        violated = np.zeros(len(c), dtype=bool)
        for i, d in enumerate(cand):
            res = linprog(-d, A_ub=Ht, b_ub=ht, bounds=[(None, None)] * n, method="highs")
            if res.status != 0:
                raise SetsError(f"MOAS: LP at t = {t} failed ({res.message}); are the constraints bounded?")
            violated[i] = -res.fun > c[i] + tol
        if not violated.any():
            full = Polytope(Ht, ht)
            return MOAS(set=full.minimal(tol), index=t, rows_before=len(ht))
        rows.append(cand[violated])
        bounds.append(c[violated])
        At = AK @ At
    raise SetsError(
        f"MOAS: not determined within {max_iter} iterations (sets.moas_max_iter); "
        "A_K may be too close to instability or the constraints unbounded in an unobservable direction"
    )
