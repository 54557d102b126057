"""Re-verification of a stored tube design: the math, not the checksum.

A design file's checksum guards against accidents (a truncated copy, a flipped
bit); anyone can recompute it after a deliberate edit. So the loaders of
``sets.json`` and ``controller.json`` re-check every claim the online law and
the replay's checks rely on, from the stored generators (A_K, W, s, α of Z) and
sets, so that every set a check or the law uses is re-derived or proven
consistent with the others:

V. a polytope stored with vertices (X, U and W: support values are taken over
   the vertices, membership tests over H) is one polytope in both forms
   (:func:`verify_vertices`): every vertex satisfies H v ≤ h, every row is
   touched (h_i = max_v H_i v), and every facet of conv(vertices) is a row of H
   (or, for a facet no row matches, implied by H: one LP) — so
   {H x ≤ h} = conv(vertices), and the replay's W_k ∈ W tests the W the tube
   was built from;
0. Z = (1 − α)⁻¹ ⊕_{i<s} A_K^i W is robustly invariant: A_K^s W ⊆ α W, i.e.
   α°(s) = max_i h_W((A_K^s)ᵀ f_i) / g_i ≤ α over the facets (f_i, g_i) of the hull
   of W's vertices (Raković et al. 2005, Theorem 2; the condition Algorithm 1
   stops on) — without it, a smaller s or α would give a smaller Z, and X̄ and Ū
   checked against it would be too large; Z's outer polytope has the faces of
   :meth:`MRPI.directions` at their exact support values (:func:`verify_outer`);
1. X̄ = X ⊖ Z and Ū = U ⊖ K Z: with the rows of X (U) those of X̄ (Ū), h̄_i =
   h_i − h_Z(H_i) row by row, with h_Z the exact support of the ε-outer mRPI set
   (Raković et al. 2005) — 8 support values over the s generators A_K^i W, no LP;
   condition (8)'s stored rows are these numbers;
2. the paper law's terminal set X̄f(0): holds the origin, inside X̄ with
   K X̄f(0) ⊆ Ū, and invariant under A_K — at its vertices (Qhull half-space
   intersection): v ∈ X̄, K v ∈ Ū and H_f A_K v ≤ h_f for every vertex v; every
   row a facet (its vertices span d − 1 dimensions) and none repeated (the MOAS
   is stored irredundant);
3. the tracking set Ω_t (:mod:`.tracking`): M_θ is the steady-state map of
   (A, B), the admissible range is the one its rows give, Ω_t holds the steady
   states (x̄_s(θ), θ) = (M_x θ, θ) at both ends of that range (so, being convex,
   at every admissible waypoint: a point-in-polytope test), and at every vertex
   w of Ω_t the constraints hold and H_ω A_w w ≤ h_ω (invariance); its rows are
   irredundant as in 2.

``benchmarks/sets.py`` times each check and the loaders on the paper's design.

Vertices make the invariance check exact for a polytope (a linear function
attains its maximum at a vertex). For X̄, Ū, X̄f(0) and Ω_t they, and every
support value of a set checked here, are derived from the set's
H-representation (what the runtime uses): vertices a file carries for them are
never trusted, since an edit could list a few points of a larger set. Check 2
also re-derives the stored supports of X̄f(0) on the rows of X̄ and Ū that give
λ(X_r) online. Each check raises :class:`SetsError` naming the key and the
excess; tolerances are relative to the bound.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from tbmpc_cli.core.errors import SetsError
from tbmpc_cli.core.limits import MAX_TERMINAL_VERTICES
from tbmpc_cli.core.tube import MRPI
from tbmpc_cli.core.polytope import Polytope
from tbmpc_cli.core.design import TrackingSet
from tbmpc_cli.sets.mrpi import INTERIOR_TOL
from tbmpc_cli.sets.tracking import augmented, steady_state_map, theta_range

#: relative tolerance of the checks (stored values are round-tripped through JSON exactly)
TOL = 1e-7


#: entries of one block of a vertices × rows product (bounds the memory of the checks: 32 MB)
_BLOCK = 1 << 22


def _excess(values: np.ndarray, bounds: np.ndarray) -> float:
    return float(np.max(values - bounds - TOL * (1.0 + np.abs(bounds)), initial=-np.inf))


def _row_max(V: np.ndarray, M: np.ndarray) -> np.ndarray:
    """max_v M_i v for every row M_i: the support values of conv(V) on the rows of M, over blocks of
    vertices (a vertices × rows product is never formed whole)."""
    step = max(1, _BLOCK // max(1, M.shape[0]))
    out = np.full(M.shape[0], -np.inf)
    for a in range(0, len(V), step):
        np.maximum(out, (V[a : a + step] @ M.T).max(axis=0), out=out)
    return out


def verify_vertices(P: Polytope, where: str, key: str) -> Polytope:
    """Check V: ``P``'s rows and its stored vertices describe one polytope; returns conv(vertices)
    (its facets, Qhull; for a 1-D set the interval)."""
    V = P.vertices
    if V is None or not len(V):
        raise SetsError(f"{where}: key '{key}': needs 'vertices'; regenerate the file")
    top = _row_max(V, P.H)
    e = _excess(top, P.h)
    if e > 0:
        raise SetsError(f"{where}: key '{key}': a vertex violates H x <= h (by {e:.3g}); H and the vertices are "
                        "not one polytope, regenerate the file")
    loose = P.h - top - TOL * (1.0 + np.abs(P.h))
    if loose.max(initial=-np.inf) > 0:
        i = int(np.argmax(loose))
        raise SetsError(f"{where}: key '{key}': row {i} of H is not touched by the vertices (h = {P.h[i]:.6g}, their "
                        f"largest value {top[i]:.6g}): {{H x <= h}} is larger than the hull of the vertices; regenerate "
                        "the file")
    try:
        hull = _hull(V)
    except SetsError as err:
        raise SetsError(f"{where}: key '{key}': the vertices: {err}") from err
    cos = hull.H @ P.H.T
    unmatched = np.flatnonzero(cos.max(axis=1, initial=-np.inf) < 1.0 - 1e-12)
    if len(unmatched):  # a facet no row repeats: {H x <= h} must still lie on its side (one LP per facet)
        try:
            sup = Polytope(P.H, P.h).support(hull.H[unmatched])
        except SetsError as err:
            raise SetsError(f"{where}: key '{key}': {err}; regenerate the file") from err
        e = _excess(np.atleast_1d(sup), hull.h[unmatched])
        if e > 0:
            raise SetsError(f"{where}: key '{key}': {{H x <= h}} reaches beyond the hull of the vertices (by {e:.3g}); "
                            "H and the vertices are not one polytope, regenerate the file")
    return hull


def _hull(V: np.ndarray) -> Polytope:
    """conv(V): Qhull's facets, or the interval of 1-D points."""
    if V.shape[1] == 1:
        return Polytope(np.array([[1.0], [-1.0]]), np.array([V[:, 0].max(), -V[:, 0].min()]), vertices=V)
    return Polytope.from_points(V)


def verify_outer(Z: MRPI, outer: Polytope, where: str) -> None:
    """Z's outer polytope: its rows are :meth:`MRPI.directions` and each offset the exact support value
    h_Z of that row (check 0)."""
    D = Z.directions()
    if outer.H.shape != D.shape or np.abs(outer.H - D).max(initial=0.0) > 1e-12:
        raise SetsError(f"{where}: key 'Z': its {len(outer.h)} faces are not the {len(D)} directions of 'mrpi' (±axes, "
                        f"±K and {Z.n_directions} spread directions); regenerate the file")
    if not np.allclose(Z.support(outer.H), outer.h, rtol=1e-9, atol=1e-12):
        raise SetsError(f"{where}: key 'Z': faces are not the support values of (1−α)⁻¹ ⊕ A_K^i W; regenerate the file")


def verify_tube(Z: MRPI, where: str, hull: Polytope | None = None) -> None:
    """A_K^s W ⊆ α W over the facets of conv(W's vertices) (``hull``, from :func:`verify_vertices`, or
    computed here), which must hold the origin inside (check 0)."""
    try:
        W = Polytope.from_points(Z.W.vertices) if hull is None else hull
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
                      where: str, condition8: Sequence[Mapping[str, Any]] | None = None) -> None:
    """X̄ = X ⊖ Z and Ū = U ⊖ K Z by support values (check 1), and the rows of ``condition8`` (name,
    bound, support, tightened, slack per row of X then U) those numbers. Where X̄ (Ū) has other rows
    than X (U) only the inclusion X̄ ⊆ X ⊖ Z is checked, by one LP per row."""
    hz_x, hz_u = Z.support(X.H), Z.support(U.H @ K)
    for key, name, S, C, hz in (("Xbar", "X̄", Xbar, X, hz_x), ("Ubar", "Ū", Ubar, U, hz_u)):
        target = C.h - hz
        same_rows = S.H.shape == C.H.shape and np.abs(S.H - C.H).max(initial=0.0) <= 1e-12
        found = S.h if same_rows else _h_rep(S).support(C.H)
        e = _excess(found, target)
        if e > 0:
            inner = "X ⊖ Z" if key == "Xbar" else "U ⊖ K Z"
            raise SetsError(f"{where}: key '{key}': {name} is not inside {inner} (by {e:.3g}); the file was edited, "
                            "regenerate it")
        short = _excess(target, found)
        if same_rows and short > 0:
            inner = "X ⊖ Z" if key == "Xbar" else "U ⊖ K Z"
            raise SetsError(f"{where}: key '{key}': {name} is not {inner} (narrower by {short:.3g}); the file was "
                            "edited, regenerate it")
    if condition8 is not None:
        _verify_condition8(condition8, np.r_[X.h, U.h], np.r_[hz_x, hz_u], where)


def _verify_condition8(rows: Sequence[Mapping[str, Any]], bound: np.ndarray, support: np.ndarray, where: str) -> None:
    """The stored rows of condition (8) are the bounds of X and U, Z's supports on them and their difference."""
    fail = f"{where}: key 'condition8'"
    if len(rows) != len(bound):
        raise SetsError(f"{fail}: expected {len(bound)} rows (one per row of X and U), got {len(rows)}; regenerate the file")
    want = {"bound": bound, "support": support, "tightened": bound - support, "slack": bound - support}
    for i, row in enumerate(rows):
        if not isinstance(row.get("name"), str):
            raise SetsError(f"{fail}: row {i} needs a 'name'; regenerate the file")
        for field, values in want.items():
            v = row.get(field)
            number = isinstance(v, (int, float)) and not isinstance(v, bool)
            if not (number and abs(v - values[i]) <= TOL * (1.0 + abs(values[i]))):
                raise SetsError(f"{fail}: row {i} ('{row['name']}') {field} is {v!r}, not {values[i]:.6g} (from X, U and "
                                "Z); the file was edited, regenerate it")


def verify_terminal(AK: np.ndarray, K: np.ndarray, Xbar: Polytope, Ubar: Polytope, Xf0: Polytope,
                    support_xbar: np.ndarray, support_ubar: np.ndarray, where: str) -> None:
    """0 ∈ X̄f(0), X̄f(0) ⊆ X̄, K X̄f(0) ⊆ Ū and A_K X̄f(0) ⊆ X̄f(0), at the vertices, its rows
    irredundant, and the stored supports h_X̄f(0)(rows of X̄), h_K X̄f(0)(rows of Ū) are the vertices' (check 2)."""
    if np.min(Xf0.h) < -TOL:
        raise SetsError(f"{where}: key 'Xf0': the terminal set does not hold the origin (row {int(np.argmin(Xf0.h))}: "
                        f"h = {np.min(Xf0.h):.3g} < 0); regenerate the file")
    V = _vertices(Xf0, where, "Xf0")
    _verify_irredundant(Xf0, V, where, "Xf0", "X̄f(0)")
    on_xbar, on_ubar = _row_max(V, Xbar.H), _row_max(V, Ubar.H @ K)
    bad = [
        ("inside X̄", _excess(on_xbar, Xbar.h)),
        ("K X̄f(0) inside Ū", _excess(on_ubar, Ubar.h)),
        ("invariant under A_K", _excess(_row_max(V, Xf0.H @ AK), Xf0.h)),
    ]
    for what, e in bad:
        if e > 0:
            raise SetsError(f"{where}: key 'Xf0': the terminal set is not {what} (by {e:.3g}); regenerate the file")
    for derived, stored in ((on_xbar, support_xbar), (on_ubar, support_ubar)):
        if not np.allclose(derived, stored, rtol=TOL, atol=TOL):
            raise SetsError(f"{where}: key 'Xf0_support': not the support values of X̄f(0) on the rows of X̄ and Ū "
                            "(λ(X_r) is computed from them); regenerate the file")


def verify_tracking(A: np.ndarray, B: np.ndarray, K: np.ndarray, Xbar: Polytope, Ubar: Polytope,
                    ts: TrackingSet, where: str, key: str = "tracking") -> None:
    """Check 3 of the module docstring: M_θ, the waypoint range, its ends' steady states in Ω_t, then
    Ω_t's rows, its constraints and invariance at its vertices."""
    Mt = steady_state_map(A, B)
    if not np.allclose(Mt, ts.Mtheta, rtol=1e-7, atol=1e-9):
        raise SetsError(f"{where}: key '{key}': M_θ is not the steady-state map of the model's A, B; regenerate the file")
    lo, hi = theta_range(Mt, Xbar, Ubar, ts.lambda_t)
    if not (np.isclose(lo, ts.theta_lo, rtol=1e-9, atol=1e-12) and np.isclose(hi, ts.theta_hi, rtol=1e-9, atol=1e-12)):
        raise SetsError(f"{where}: key '{key}': the admissible waypoint range [{ts.theta_lo:g}, {ts.theta_hi:g}] is not "
                        f"the one of λ_t (X̄ × Ū), [{lo:g}, {hi:g}]; regenerate the file")
    ends = np.array([[*(ts.Mx * th), th] for th in (ts.theta_lo, ts.theta_hi)])
    out = (ends @ ts.omega.H.T - ts.omega.h - TOL * (1.0 + np.abs(ts.omega.h))).max(axis=1)
    if out.max() > 0:
        th = (ts.theta_lo, ts.theta_hi)[int(np.argmax(out))]
        raise SetsError(f"{where}: key '{key}': Ω_t does not hold the steady state (x̄_s(θ), θ) of the admissible "
                        f"waypoint θ = {th:g} (by {out.max():.3g}), an end of the range [{ts.theta_lo:g}, "
                        f"{ts.theta_hi:g}]; regenerate the file")
    Aw, C, c = augmented(A, B, K, Mt, Xbar, Ubar, ts.lambda_t)
    V = _vertices(ts.omega, where, key)
    _verify_irredundant(ts.omega, V, where, key, "Ω_t")
    for what, e in (("inside the constraints", _excess(_row_max(V, C), c)),
                    ("invariant under the terminal law", _excess(_row_max(V, ts.omega.H @ Aw), ts.omega.h))):
        if e > 0:
            raise SetsError(f"{where}: key '{key}': Ω_t is not {what} (by {e:.3g}); regenerate the file")


def _verify_irredundant(P: Polytope, V: np.ndarray, where: str, key: str, name: str) -> None:
    """Every row of ``P`` is a facet and none is repeated — the sets are written irredundant, so an
    added row is an edit (one that leaves the set as it was still costs the online QP a row per step).
    A facet of a d-polytope holds vertices spanning d − 1 dimensions: ≥ d of ``V`` lie on the row
    (within the tolerance) and their scatter matrix has d − 1 eigenvalues above (1e-6 · size)² per
    vertex, with size the set's extent (the paper's facets: above (1e-3)²). A row touching no vertex
    is loose; one touching only a lower face is a supporting plane of an edge or a vertex."""
    d = P.dim
    c = V.mean(axis=0)
    Vc = V - c
    hc = P.h - P.H @ c
    tol = TOL * (1.0 + np.abs(P.h))
    count = np.zeros(len(hc))
    first = np.zeros((len(hc), d))
    second = np.zeros((len(hc), d, d))
    top = np.full(len(hc), -np.inf)
    outer = (Vc[:, :, None] * Vc[:, None, :]).reshape(len(V), d * d)
    step = max(1, _BLOCK // max(1, len(hc)))
    for a in range(0, len(V), step):
        vals = Vc[a : a + step] @ P.H.T
        np.maximum(top, vals.max(axis=0), out=top)
        on = (vals >= hc - tol).astype(float)  # (block, rows)
        count += on.sum(axis=0)
        first += on.T @ Vc[a : a + step]
        second += (on.T @ outer[a : a + step]).reshape(len(hc), d, d)
    loose = hc - top - tol
    if loose.max(initial=-np.inf) > 0:
        raise SetsError(f"{where}: key '{key}': {int(np.sum(loose > 0))} rows of {name} touch no vertex of it "
                        f"(redundant rows, e.g. row {int(np.argmax(loose))}); the file was edited, regenerate it")
    k = np.maximum(count, 1.0)
    scatter = second - first[:, :, None] * first[:, None, :] / k[:, None, None]
    spread = np.linalg.eigvalsh(scatter)[:, 1] / k if d > 1 else np.ones(len(hc))
    size = max(float(np.abs(Vc).max(initial=0.0)), 1e-300)  # the set's own extent: the check is scale-free
    not_facet = (count < d) | (spread <= (1e-6 * size) ** 2)
    if not_facet.any():
        raise SetsError(f"{where}: key '{key}': {int(not_facet.sum())} rows of {name} are not facets (they touch only "
                        f"an edge or a vertex, e.g. row {int(np.argmax(not_facet))}): redundant rows; the file was "
                        "edited, regenerate it")
    if len(np.unique(np.c_[P.H, P.h], axis=0)) < len(P.h):
        raise SetsError(f"{where}: key '{key}': {name} repeats a row; the file was edited, regenerate it")


def _h_rep(P: Polytope) -> Polytope:
    """``P`` by its H-representation alone (module docstring: stored vertices are not trusted)."""
    return Polytope(P.H, P.h)


def _vertices(P: Polytope, where: str, key: str) -> np.ndarray:
    """The vertices of ``P`` enumerated from its H-representation (at most MAX_TERMINAL_VERTICES)."""
    try:
        V = _h_rep(P).vertex_enumeration()
    except SetsError as err:
        raise SetsError(f"{where}: key '{key}': {err}") from err
    if len(V) > MAX_TERMINAL_VERTICES:
        raise SetsError(f"{where}: key '{key}': its {len(P.h)} rows make {len(V):,} vertices, above "
                        f"{MAX_TERMINAL_VERTICES:,} (MAX_TERMINAL_VERTICES); regenerate the file")
    return V
