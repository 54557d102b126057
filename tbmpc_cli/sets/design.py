"""The offline TBMPC design of the paper (§3, §5.1) and ``sets.json``.

Given the model (2) (A, B), the gain K of (6), the disturbance set W and the
constraints (3):

1. A_K = A + B K must be Schur (error dynamics (7));
2. Z: the ε-outer mRPI approximation (Raković et al. 2005, :mod:`.mrpi`), ε
   applied to states scaled by the constraint half-ranges;
3. tightening by support values, never an explicit Z:
   X̄ = X ⊖ Z = {H x <= h − h_Z(H_i)},  Ū = U ⊖ K Z = {±u <= u_max − h_Z(±Kᵀ)};
4. condition (8), Z ⊆ X and K Z ⊆ U, i.e. h_Z(H_i) <= h_i − margin per row;
   failing it is an infeasible design (exit 1) naming the row and the excess;
5. P from the Lyapunov equation A_Kᵀ P A_K − P + Q + Kᵀ R K = 0 (docs/design.md §3;
   the paper's text says Riccati but prints this equation);
6. the terminal set X̄f(0): the MOAS of x⁺ = A_K x under x ∈ X̄, K x ∈ Ū
   (Gilbert & Tan 1991, :mod:`.moas`), with its support values in the rows of
   X̄ and Ū stored so that λ(X_r) has a closed form online (:meth:`tbmpc_cli.core.design.TubeDesign.terminal_lambda`);
7. the terminal set for tracking Ω_t over (x̄, θ) and the admissible waypoint range
   (Limon et al. 2008/2010, :mod:`.tracking`).

Both terminal sets are computed, so that either online law can be exported from
one ``sets.json`` (``controller.law``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from tbmpc_cli.core.config import ConstraintsConfig, ControllerConfig, SetsConfig
from tbmpc_cli.core.design import STATE_NAMES, TubeDesign
from tbmpc_cli.core.errors import InfeasibleDesign, SetsError
from tbmpc_cli.core.model import LinearModel
from tbmpc_cli.core.polytope import Polytope
from tbmpc_cli.core.tube import MRPI, require_schur
from tbmpc_cli.sets.moas import moas
from tbmpc_cli.sets.mrpi import mrpi_outer
from tbmpc_cli.sets.tracking import tracking_set


# --------------------------------------------------------------------------- pieces


def constraint_sets(c: ConstraintsConfig) -> tuple[Polytope, Polytope, list[str], list[str]]:
    """X and U of (3) as polytopes with rows [I; −I] (upper bounds first) and row names."""
    lo, hi = c.position
    X = Polytope.from_box([lo, -c.velocity, -c.angle], [hi, c.velocity, c.angle])
    U = Polytope.from_box([-c.input], [c.input])
    x_names = [f"{s} <= {b:g}" for s, b in zip(STATE_NAMES, X.h[:3])] + [
        f"{s} >= {-b:g}" for s, b in zip(STATE_NAMES, X.h[3:])
    ]
    u_names = [f"input <= {c.input:g}", f"input >= {-c.input:g}"]
    return X, U, x_names, u_names


def state_scale(c: ConstraintsConfig) -> np.ndarray:
    """Half-ranges of the state constraints: ε is applied to x / scale (see :mod:`.mrpi`)."""
    lo, hi = c.position
    return np.array([(hi - lo) / 2.0, c.velocity, c.angle])


def lyapunov_P(AK: np.ndarray, Q: np.ndarray, K: np.ndarray, R: np.ndarray) -> np.ndarray:
    """P solving A_Kᵀ P A_K − P + Q + Kᵀ R K = 0 (requires A_K Schur)."""
    require_schur(AK)
    P = solve_discrete_lyapunov(AK.T, Q + K.T @ R @ K)
    return 0.5 * (P + P.T)


@dataclass
class Tightening:
    """X̄, Ū and the condition (8) row by row."""

    Xbar: Polytope
    Ubar: Polytope
    #: one entry per row of X then U: name, bound h_i, support h_Z (or h_KZ), tightened bound, slack h_i − h_Z
    rows: list[dict[str, Any]]
    margin: float

    @property
    def feasible(self) -> bool:
        return all(r["slack"] >= self.margin for r in self.rows)

    def worst(self) -> dict[str, Any]:
        return min(self.rows, key=lambda r: r["slack"])

    def failure(self) -> str:
        """One line naming every failing row of condition (8) and by how much."""
        bad = [r for r in self.rows if r["slack"] < self.margin]
        parts = [f"'{r['name']}' by {self.margin - r['slack']:.4g} (support of Z {r['support']:.4g})" for r in bad]
        empty = ""
        if self.Xbar.is_empty():
            empty = "X̄ = X ⊖ Z is empty; "
        elif self.Ubar.h.sum() < 0:
            empty = "Ū = U ⊖ KZ is empty; "
        return (
            f"condition (8) fails: {empty}Z exceeds the constraints on {', '.join(parts)}; "
            "reduce W (identification, α/β), change K, or relax the constraints"
        )


def tighten(
    Z: MRPI, K: np.ndarray, X: Polytope, U: Polytope, x_names: Sequence[str], u_names: Sequence[str], margin: float
) -> Tightening:
    """X̄ = X ⊖ Z and Ū = U ⊖ KZ by one support value per row; condition (8) with ``margin``."""
    hz_x = Z.support(X.H)
    hz_u = Z.support(U.H @ K)  # h_{KZ}(d) = h_Z(Kᵀ d)
    rows = [
        {"name": n, "bound": float(b), "support": float(s), "tightened": float(b - s), "slack": float(b - s)}
        for n, b, s in zip([*x_names, *u_names], np.r_[X.h, U.h], np.r_[hz_x, hz_u])
    ]
    return Tightening(Xbar=X.pontryagin(hz_x), Ubar=U.pontryagin(hz_u), rows=rows, margin=margin)


# --------------------------------------------------------------------------- the design


def design_sets(
    model: LinearModel, W: Polytope, controller: ControllerConfig, constraints: ConstraintsConfig,
    sets: SetsConfig = SetsConfig(),
) -> TubeDesign:
    """The full offline design (module docstring). Raises :class:`SetsError` (exit 2) for bad
    input (non-Schur A_K, W without the origin inside) and :class:`InfeasibleDesign` (exit 1) when
    condition (8) fails."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    A, B = model.A, model.B.reshape(3, 1)
    K = np.asarray(controller.K, dtype=float).reshape(1, 3)
    if W.dim != 3:
        raise SetsError(f"W lives in R^{W.dim}; the model's state has 3 components")
    AK = A + B @ K
    require_schur(AK, "A_K = A + B K (controller.K with the model's A, B)")
    X, U, x_names, u_names = constraint_sets(constraints)

    Z = mrpi_outer(
        AK,
        W,
        sets.epsilon,
        scale=state_scale(constraints),
        max_s=sets.max_s,
        extra_directions=K,
        n_directions=sets.directions,
    )
    timings["mrpi"] = time.perf_counter() - t0
    t = time.perf_counter()
    tight = tighten(Z, K, X, U, x_names, u_names, sets.margin)
    Zo = Z.outer
    timings["tightening"] = time.perf_counter() - t
    if not tight.feasible:
        raise InfeasibleDesign(tight.failure())

    Q = np.diag(controller.Q)
    R = np.array([[controller.R]])
    P = lyapunov_P(AK, Q, K, R)

    t = time.perf_counter()
    C = np.vstack([tight.Xbar.H, tight.Ubar.H @ K])
    c = np.concatenate([tight.Xbar.h, tight.Ubar.h])
    mo = moas(AK, C, c, max_iter=sets.moas_max_iter)
    timings["moas"] = time.perf_counter() - t
    Xf0 = mo.set
    t = time.perf_counter()
    track = tracking_set(A, B, K, tight.Xbar, tight.Ubar, sets.lambda_t, max_iter=sets.moas_max_iter)
    timings["omega_t"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    return TubeDesign(
        tau=model.tau, A=A, B=B, K=K, AK=AK, Q=Q, R=R, N=controller.N, P=P, X=X, U=U, W=Z.W, mrpi=Z, Z=Zo,
        Xbar=tight.Xbar, Ubar=tight.Ubar, Xf0=Xf0, xf0_support_xbar=Xf0.support(tight.Xbar.H),
        xf0_support_ubar=Xf0.support(tight.Ubar.H @ K), moas_index=mo.index, tracking=track,
        condition8=tight.rows, margin=tight.margin, timings=timings,
    )
