"""Re-verification of a stored tube design: the math, not the checksum.

A design file's checksum guards against accidents (a truncated copy, a flipped
bit); anyone can recompute it after a deliberate edit. So the loaders of
``sets.json`` and ``controller.json`` re-check every claim the online law
relies on, from the stored generators (A_K, W, s, α of Z) and sets:

0. Z = (1 − α)⁻¹ ⊕_{i<s} A_K^i W is robustly invariant: A_K^s W ⊆ α W, i.e.
   α°(s) = max_i h_W((A_K^s)ᵀ f_i) / g_i ≤ α over the facets (f_i, g_i) of the hull
   of W's vertices (Raković et al. 2005, Theorem 2; the condition Algorithm 1
   stops on) — without it, a smaller s or α would give a smaller Z, and X̄ and Ū
   checked against it would be too large;
1. X̄ ⊆ X ⊖ Z and Ū ⊆ U ⊖ K Z: h_X̄(H_i) ≤ h_X,i − h_Z(H_i) row by row, with h_Z
   the exact support of the ε-outer mRPI set (Raković et al. 2005) — 8 support
   values over the s generators A_K^i W;
2. the paper law's terminal set X̄f(0): inside X̄ with K X̄f(0) ⊆ Ū, and
   invariant under A_K — at its vertices (Qhull half-space intersection):
   v ∈ X̄, K v ∈ Ū and H_f A_K v ≤ h_f for every vertex v;
3. the tracking set Ω_t (:mod:`.tracking`): M_θ is the steady-state map of
   (A, B), the admissible range is the one its rows give, and at every vertex
   w of Ω_t the constraints hold and H_ω A_w w ≤ h_ω (invariance).

``benchmarks/sets.py`` times each check and the loaders on the paper's design.

Vertices make the invariance check exact for a polytope (a linear function
attains its maximum at a vertex). They, and every support value of a set
checked here, are derived from the set's H-representation (what the runtime
uses): vertices a file carries for X̄, Ū, X̄f(0) or Ω_t are never trusted, since
an edit could list a few points of a larger set. Check 2 also re-derives the
stored supports of X̄f(0) on the rows of X̄ and Ū that give λ(X_r) online. Each
check raises :class:`SetsError` naming the key and the excess; tolerances are
relative to the bound.
"""

from __future__ import annotations

import numpy as np

from tbmpc_cli.core.errors import SetsError
from tbmpc_cli.core.tube import MRPI
from tbmpc_cli.core.polytope import Polytope
from tbmpc_cli.core.design import TrackingSet
from tbmpc_cli.sets.mrpi import INTERIOR_TOL
from tbmpc_cli.sets.tracking import augmented, steady_state_map, theta_range

#: relative tolerance of the checks (stored values are round-tripped through JSON exactly)
TOL = 1e-7


def _excess(values: np.ndarray, bounds: np.ndarray) -> float:
    return float(np.max(values - bounds - TOL * (1.0 + np.abs(bounds)), initial=-np.inf))


def verify_tube(Z: MRPI, where: str) -> None:
    """A_K^s W ⊆ α W over the facets of conv(W's vertices), which must hold the origin inside (check 0)."""
    try:
        W = Polytope.from_points(Z.W.vertices)
    except SetsError as err:
        raise SetsError(f"{where}: key 'W': {err}") from err
    if np.min(W.h) <= INTERIOR_TOL * max(float(np.abs(Z.W.vertices).max()), 1e-300):
        raise SetsError(f"{where}: key 'W': its vertices do not hold the origin in their interior; the tube does not "
                        "exist, regenerate the file")
    AKs = np.linalg.matrix_power(Z.AK, Z.s)
    alpha0 = float(((W.H @ AKs @ Z.W.vertices.T).max(axis=1) / W.h).max())
    if alpha0 > Z.alpha + TOL:
        raise SetsError(f"{where}: key 'mrpi': Z is not robustly invariant: A_K^s W ⊄ α W for s = {Z.s}, α = "
                        f"{Z.alpha:.3g} (needs α >= {alpha0:.3g}); the file was edited, regenerate it")


def verify_tightening(Z: MRPI, K: np.ndarray, X: Polytope, U: Polytope, Xbar: Polytope, Ubar: Polytope,
                      where: str) -> None:
    """X̄ ⊆ X ⊖ Z and Ū ⊆ U ⊖ K Z by support values (check 1)."""
    e = _excess(_h_rep(Xbar).support(X.H), X.h - Z.support(X.H))
    if e > 0:
        raise SetsError(f"{where}: key 'Xbar': X̄ is not inside X ⊖ Z (by {e:.3g}); the file was edited, regenerate it")
    e = _excess(_h_rep(Ubar).support(U.H), U.h - Z.support(U.H @ K))
    if e > 0:
        raise SetsError(f"{where}: key 'Ubar': Ū is not inside U ⊖ K Z (by {e:.3g}); the file was edited, regenerate it")


def verify_terminal(AK: np.ndarray, K: np.ndarray, Xbar: Polytope, Ubar: Polytope, Xf0: Polytope,
                    support_xbar: np.ndarray, support_ubar: np.ndarray, where: str) -> None:
    """X̄f(0) ⊆ X̄, K X̄f(0) ⊆ Ū and A_K X̄f(0) ⊆ X̄f(0), at the vertices, and the stored supports
    h_X̄f(0)(rows of X̄), h_K X̄f(0)(rows of Ū) are the vertices' (check 2)."""
    V = _vertices(Xf0, where, "Xf0")
    bad = [
        ("inside X̄", _excess(V @ Xbar.H.T, Xbar.h)),
        ("K X̄f(0) inside Ū", _excess(V @ (Ubar.H @ K).T, Ubar.h)),
        ("invariant under A_K", _excess(V @ (Xf0.H @ AK).T, Xf0.h)),
    ]
    for what, e in bad:
        if e > 0:
            raise SetsError(f"{where}: key 'Xf0': the terminal set is not {what} (by {e:.3g}); regenerate the file")
    for derived, stored in ((V @ Xbar.H.T, support_xbar), (V @ (Ubar.H @ K).T, support_ubar)):
        if not np.allclose(derived.max(axis=0), stored, rtol=TOL, atol=TOL):
            raise SetsError(f"{where}: key 'Xf0_support': not the support values of X̄f(0) on the rows of X̄ and Ū "
                            "(λ(X_r) is computed from them); regenerate the file")


def verify_tracking(A: np.ndarray, B: np.ndarray, K: np.ndarray, Xbar: Polytope, Ubar: Polytope,
                    ts: TrackingSet, where: str, key: str = "tracking") -> None:
    """Check 3 of the module docstring."""
    Mt = steady_state_map(A, B)
    if not np.allclose(Mt, ts.Mtheta, rtol=1e-7, atol=1e-9):
        raise SetsError(f"{where}: key '{key}': M_θ is not the steady-state map of the model's A, B; regenerate the file")
    lo, hi = theta_range(Mt, Xbar, Ubar, ts.lambda_t)
    if not (np.isclose(lo, ts.theta_lo, rtol=1e-9, atol=1e-12) and np.isclose(hi, ts.theta_hi, rtol=1e-9, atol=1e-12)):
        raise SetsError(f"{where}: key '{key}': the admissible waypoint range [{ts.theta_lo:g}, {ts.theta_hi:g}] is not "
                        f"the one of λ_t (X̄ × Ū), [{lo:g}, {hi:g}]; regenerate the file")
    Aw, C, c = augmented(A, B, K, Mt, Xbar, Ubar, ts.lambda_t)
    V = _vertices(ts.omega, where, key)
    for what, e in (("inside the constraints", _excess(V @ C.T, c)),
                    ("invariant under the terminal law", _excess(V @ (ts.omega.H @ Aw).T, ts.omega.h))):
        if e > 0:
            raise SetsError(f"{where}: key '{key}': Ω_t is not {what} (by {e:.3g}); regenerate the file")


def _h_rep(P: Polytope) -> Polytope:
    """``P`` by its H-representation alone (module docstring: stored vertices are not trusted)."""
    return Polytope(P.H, P.h)


def _vertices(P: Polytope, where: str, key: str) -> np.ndarray:
    """The vertices of ``P`` enumerated from its H-representation."""
    try:
        return _h_rep(P).vertex_enumeration()
    except SetsError as err:
        raise SetsError(f"{where}: key '{key}': {err}") from err
