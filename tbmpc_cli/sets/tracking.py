"""The terminal set for tracking, Ω_t, of tube-based MPC for tracking.

D. Limon, I. Alvarado, T. Alamo, E. F. Camacho, "MPC for tracking piecewise
constant references for constrained linear systems", Automatica 44 (2008)
2382–2387 (§3–4), made robust with the tube of Mayne et al. 2005 in D. Limon,
I. Alvarado, T. Alamo, E. F. Camacho, "Robust tube-based MPC for tracking of
constrained linear systems with additive disturbances", J. Process Control 20
(2010) 248–260 (§4): the nominal system is the one of the paper's law,
X̄_{k+1} = A X̄_k + B Ū_k with X̄ = X ⊖ Z, Ū = U ⊖ K Z.

Steady states. (x̄_s, ū_s) with (A − I) x̄_s + B ū_s = 0 form the null space of
[A − I, B]; for the horizontal model (position integrates velocity) it is one
dimensional and spanned by the position, so the steady states are
(x̄_s, ū_s) = M_θ θ with M_θ normalised to a unit position component: θ is the
steady-state position (Limon 2008, eq. (4) with M_θ from the null space).

Ω_t. The augmented state w = (x̄, θ) under the terminal law
ū = K (x̄ − x̄_s) + ū_s evolves as

    w⁺ = A_w w,   A_w = [[A_K, B (M_u − K M_x)], [0, 1]],

and must satisfy x̄ ∈ X̄, K (x̄ − x̄_s) + ū_s ∈ Ū and, so that the set is
finitely determined (Limon 2008, §4, Remark 3 — A_w has the eigenvalue 1 of
θ), the steady state itself in λ_t (X̄ × Ū) with λ_t ∈ (0, 1). Ω_t is the
maximal admissible invariant set of A_w under these constraints, computed by
Gilbert & Tan's algorithm (:func:`tbmpc_cli.sets.moas.moas`: rows pruned,
redundancy removed); the λ_t rows are constant along trajectories and so are
never repeated.

Admissible waypoints. A waypoint r is the steady state θ_r = r; it is
admissible when M_θ r ∈ λ_t (X̄ × Ū), an interval [θ_lo, θ_hi] computed in
closed form from the rows (:func:`theta_range`).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import null_space

from tbmpc_cli.core.design import TrackingSet
from tbmpc_cli.core.errors import SetsError
from tbmpc_cli.core.polytope import Polytope
from tbmpc_cli.sets.moas import moas

def steady_state_map(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """M_θ: the null space of [A − I, B], one-dimensional, scaled to a unit position component."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    ns = null_space(np.hstack([A - np.eye(A.shape[0]), B]))
    if ns.shape[1] != 1:
        raise SetsError(
            f"the model has a {ns.shape[1]}-dimensional set of steady states (null space of [A − I, B]); "
            "tracking needs exactly one (the position): check the identified A, B"
        )
    m = ns[:, 0]
    if abs(m[0]) < 1e-9 * np.abs(m).max():
        raise SetsError("the model's steady states do not move the position (null space of [A − I, B]); "
                        "no waypoint can be tracked: check the identified A, B")
    m = m / m[0]
    m[np.abs(m) < 1e-12] = 0.0  # round-off of the null space (e.g. v, φ, u of a pure integrator)
    return m


def theta_range(Mtheta: np.ndarray, Xbar: Polytope, Ubar: Polytope, lambda_t: float) -> tuple[float, float]:
    """[θ_lo, θ_hi] = {θ | M_x θ ∈ λ_t X̄, M_u θ ∈ λ_t Ū} by the ratio test over the rows."""
    g = np.r_[Xbar.H @ Mtheta[:-1], Ubar.H.ravel() * Mtheta[-1]]
    b = lambda_t * np.r_[Xbar.h, Ubar.h]
    if np.any(b <= 0):
        raise SetsError("X̄ × Ū must contain the origin in its interior for tracking")
    hi = min((bi / gi for gi, bi in zip(g, b) if gi > 1e-12), default=np.inf)
    lo = max((bi / gi for gi, bi in zip(g, b) if gi < -1e-12), default=-np.inf)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise SetsError("the admissible steady states are unbounded; X̄ must bound the position")
    return float(lo), float(hi)


def augmented(
    A: np.ndarray, B: np.ndarray, K: np.ndarray, Mt: np.ndarray, Xbar: Polytope, Ubar: Polytope, lambda_t: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A_w and the constraints C_w w ≤ c_w of the augmented system (module docstring) for the
    steady-state map M_θ = ``Mt``; rows that vanish (e.g. the input's steady-state rows when M_u = 0)
    are dropped."""
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, 1)
    K = np.asarray(K, dtype=float).reshape(1, n)
    Mx, Mu = Mt[:-1].reshape(n, 1), float(Mt[-1])
    AK = A + B @ K
    g = Mu - (K @ Mx).item()  # the input's dependence on θ under the terminal law
    Aw = np.block([[AK, B * g], [np.zeros((1, n)), np.ones((1, 1))]])
    Hx, hx, Hu, hu = Xbar.H, Xbar.h, Ubar.H, Ubar.h
    # x̄ ∈ X̄;  K x̄ + (M_u − K M_x) θ ∈ Ū;  M_x θ ∈ λ_t X̄;  M_u θ ∈ λ_t Ū
    C = np.vstack([
        np.hstack([Hx, np.zeros((len(hx), 1))]),
        np.hstack([Hu @ K, Hu * g]),
        np.hstack([np.zeros((len(hx), n)), Hx @ Mx]),
        np.hstack([np.zeros((len(hu), n)), Hu * Mu]),
    ])
    c = np.r_[hx, hu, lambda_t * hx, lambda_t * hu]
    keep = np.linalg.norm(C, axis=1) > 1e-12
    return Aw, C[keep], c[keep]


def tracking_set(
    A: np.ndarray, B: np.ndarray, K: np.ndarray, Xbar: Polytope, Ubar: Polytope,
    lambda_t: float, *, max_iter: int = 500,
) -> TrackingSet:
    """Ω_t of the module docstring (Limon et al. 2008 §4; Gilbert & Tan 1991 Alg. 3.2) for λ_t
    (``sets.lambda_t`` of the config)."""
    if not 0 < lambda_t < 1:
        raise SetsError(f"lambda_t must lie in (0, 1) for Ω_t to be finitely determined, got {lambda_t:g}")
    Mt = steady_state_map(A, B)
    Aw, C, c = augmented(A, B, K, Mt, Xbar, Ubar, lambda_t)
    mo = moas(Aw, C, c, max_iter=max_iter)
    lo, hi = theta_range(Mt, Xbar, Ubar, lambda_t)
    return TrackingSet(Mtheta=Mt, lambda_t=float(lambda_t), omega=mo.set, index=mo.index, theta_lo=lo, theta_hi=hi)
