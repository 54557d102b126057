"""The ε-outer approximation of the minimal RPI set of Z⁺ = A_K Z + W, eq. (7), (9).

Algorithm 1 of S. V. Raković, E. C. Kerrigan, K. I. Kouramas, D. Q. Mayne,
"Invariant approximations of the minimal robust positively invariant set",
IEEE TAC 50(3), 2005. With W = {w | f_iᵀ w <= g_i} containing the origin in
its interior (Assumption 1 of the paper):

* α°(s) = max_i h_W((A_K^s)ᵀ f_i) / g_i, the smallest α with A_K^s W ⊆ α W;
* M(s) = max_j max( Σ_{i<s} h_W((A_K^i)ᵀ e_j), Σ_{i<s} h_W(−(A_K^i)ᵀ e_j) ) —
  built from the *rows* of A_K^i (h_W((A_K^i)ᵀ e_j) = max_{w∈W} (A_K^i w)_j);
* increase s until α°(s) <= ε / (ε + M(s)); α := α°(s). Then
  Z = (1 − α)⁻¹ ⊕_{i<s} A_K^i W is RPI and Z ⊆ F_∞ ⊕ B_∞(ε) (Theorem 3 there).

Traps handled here (docs/design.md §4): α°(s) is not monotone, so the loop never
stops early on it; ε is absolute in the ∞-norm, so it is applied to the scaled
state x̃ = diag(scale)⁻¹ x (the ∞-ball becomes the box Π[−ε·scale_j, ε·scale_j]:
ε means the same fraction of every state's range); Z is never built: all that
is needed is its support function

    h_Z(d) = (1 − α)⁻¹ Σ_{i<s} h_W((A_K^i)ᵀ d),   h_W(d) = max over W's vertices,

an outer polytope over many directions (each face an exact support value),
and exact membership z ∈ Z by an LP over the generators A_K^i w_v.
Scaling does not change Z, α°(s) or s's stopping rule except through M(s):
A_K^s W ⊆ α W is coordinate-free and T⁻¹ ⊕ Ã^i W̃ = ⊕ A^i W.
"""

from __future__ import annotations

import numpy as np

from tbmpc_cli.core.errors import SetsError
from tbmpc_cli.core.polytope import Polytope
from tbmpc_cli.core.tube import MRPI, require_schur

#: how deep inside a facet W's offsets must be (relative to W's size) for "origin in the interior"
INTERIOR_TOL = 1e-9


def mrpi_outer(
    AK: np.ndarray,
    W: Polytope,
    epsilon: float,
    *,
    scale: np.ndarray | None = None,
    max_s: int = 5000,
    extra_directions: np.ndarray | None = None,
    n_directions: int = 200,
) -> MRPI:
    """Raković et al. 2005, Algorithm 1 (see the module docstring).

    ``scale`` (n,) makes ε a bound in the ∞-norm of x̃ = x / scale (default: no
    scaling). Raises :class:`SetsError` when A_K is not Schur, when W does not
    contain the origin in its interior (a flat W, or one offset from 0), or when
    s exceeds ``max_s``.
    """
    AK = np.atleast_2d(np.asarray(AK, dtype=float))
    n = AK.shape[0]
    if AK.shape != (n, n) or W.dim != n:
        raise SetsError(f"mRPI: A_K is {AK.shape} but W lives in R^{W.dim}")
    if not 0 < epsilon < 1:
        raise SetsError(f"mRPI: epsilon must be in (0, 1), got {epsilon}")
    rho = require_schur(AK)
    scale = np.ones(n) if scale is None else np.asarray(scale, dtype=float).reshape(n)
    if not np.all(scale > 0):
        raise SetsError("mRPI: every state scale must be > 0")

    W = W if W.vertices is not None else Polytope(W.H, W.h, vertices=W.vertex_enumeration(), note=W.note)
    V = W.vertices
    size = max(float(np.abs(V).max()), 1e-300)
    g = W.h
    if np.min(g) <= INTERIOR_TOL * size:
        i = int(np.argmin(g))
        why = W.note or f"the facet with normal {np.round(W.H[i], 4).tolist()} passes at {g[i]:.3g} from the origin"
        raise SetsError(
            "W must contain the origin in its interior (Assumption 1 of the paper; Raković 2005 needs it): "
            f"{why}. Inflate W or check the model's residuals", remedy="inflate"
        )
    F = W.H

    msum_pos = np.zeros(n)
    msum_neg = np.zeros(n)
    P = np.eye(n)  # A_K^(s−1) at the top of the loop
    history: list[float] = []
    for s in range(1, max_s + 1):
        G = V @ P.T  # vertices of A_K^(s−1) W
        msum_pos += G.max(axis=0)
        msum_neg += (-G).max(axis=0)
        P = AK @ P  # A_K^s
        alpha0 = float(((F @ P @ V.T).max(axis=1) / g).max())
        alpha0 = max(alpha0, 0.0)
        history.append(alpha0)
        M = float(np.max(np.maximum(msum_pos, msum_neg) / scale))
        if alpha0 <= epsilon / (epsilon + M):
            return MRPI(
                AK=AK, W=W, s=s, alpha=alpha0, epsilon=epsilon, scale=scale, M=M, alpha_history=history,
                extra_directions=extra_directions, n_directions=n_directions,
            )
    raise SetsError(
        f"mRPI: Algorithm 1 did not terminate within s = {max_s} (spectral radius of A_K {rho:.5f}, "
        f"last alpha°(s) = {history[-1]:.3g}); raise sets.max_s or loosen sets.epsilon"
    )
