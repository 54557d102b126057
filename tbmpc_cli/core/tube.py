"""The tube Z = (1 − α)⁻¹ ⊕_{i<s} A_K^i W of eq. (7), (9), given by its generators.

The type shared by the set computations, the controller and the replay: its
support function h_Z(d) = (1 − α)⁻¹ Σ_{i<s} h_W((A_K^i)ᵀ d) (h_W: max over
W's vertices), an outer polytope over many directions (each face an exact
support value), and exact ∞-norm distance and membership z ∈ Z by an LP over
the generators A_K^i w_v. Z itself is never enumerated. How s and α are chosen
(Raković et al. 2005, Algorithm 1) is :func:`tbmpc_cli.sets.mrpi.mrpi_outer`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

from tbmpc_cli.core.errors import SetsError
from tbmpc_cli.core.polytope import Polytope, spread_directions

#: directions per einsum chunk (bounds memory: chunk × s × n_vertices floats)
_CHUNK_ELEMS = 4_000_000


def spectral_radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def require_schur(AK: np.ndarray, what: str = "A_K = A + B K") -> float:
    """Spectral radius of A_K, or :class:`SetsError` when it is not < 1."""
    rho = spectral_radius(AK)
    if not rho < 1.0:
        eig = ", ".join(f"{e:.4g}" for e in np.linalg.eigvals(AK))
        raise SetsError(
            f"{what} is not Schur (spectral radius {rho:.5f} >= 1; eigenvalues {eig}): "
            "choose a stabilising K (controller.K) or check the model"
        )
    return rho


@dataclass
class MRPI:
    """Z = (1 − α)⁻¹ ⊕_{i<s} A_K^i W, given by its generators (never enumerated)."""

    AK: np.ndarray
    W: Polytope
    s: int
    alpha: float
    epsilon: float
    scale: np.ndarray
    M: float
    #: α°(1), ..., α°(s): the (non-monotone) sequence the loop went through
    alpha_history: list[float] = field(default_factory=list, repr=False)
    #: extra directions (e.g. ±Kᵀ) always included in the outer polytope
    extra_directions: np.ndarray | None = None
    n_directions: int = 200

    @property
    def dim(self) -> int:
        return self.AK.shape[0]

    @property
    def factor(self) -> float:
        """(1 − α)⁻¹."""
        return 1.0 / (1.0 - self.alpha)

    @cached_property
    def generators(self) -> np.ndarray:
        """(s, n_v, n): the vertices of A_K^i W for i < s (rows A_K^i w_v)."""
        V = self.W.vertices
        out = np.empty((self.s, V.shape[0], self.dim))
        P = np.eye(self.dim)
        for i in range(self.s):
            out[i] = V @ P.T
            P = self.AK @ P
        return out

    # ------------------------------------------------------------------ support

    def support(self, D: np.ndarray) -> np.ndarray | float:
        """h_Z(d) = (1 − α)⁻¹ Σ_{i<s} max_v dᵀ A_K^i w_v, vectorised over the rows of D."""
        D = np.asarray(D, dtype=float)
        single = D.ndim == 1
        D2 = np.atleast_2d(D)
        G = self.generators
        step = max(1, _CHUNK_ELEMS // max(1, G.shape[0] * G.shape[1]))
        vals = np.empty(len(D2))
        for a in range(0, len(D2), step):
            vals[a : a + step] = np.einsum("kn,svn->ksv", D2[a : a + step], G).max(axis=2).sum(axis=1)
        vals *= self.factor
        return float(vals[0]) if single else vals

    def support_points(self, D: np.ndarray) -> np.ndarray:
        """For each row d of D a point of Z attaining h_Z(d) (sum of the maximising generators)."""
        D2 = np.atleast_2d(np.asarray(D, dtype=float))
        G = self.generators
        idx = np.einsum("kn,svn->ksv", D2, G).argmax(axis=2)  # (k, s)
        pts = G[np.arange(self.s)[None, :], idx].sum(axis=1)  # (k, n)
        return self.factor * pts

    # ------------------------------------------------------------------ polytopes

    def directions(self) -> np.ndarray:
        """±axes, the extra directions (±Kᵀ), and ``n_directions`` spread directions taken
        uniformly in the scaled state and mapped back (normal d̃ ↦ diag(scale)⁻¹ d̃)."""
        n = self.dim
        parts = [np.eye(n), -np.eye(n)]
        if self.extra_directions is not None and len(self.extra_directions):
            E = np.atleast_2d(self.extra_directions)
            parts += [E, -E]
        S = spread_directions(n, self.n_directions) / self.scale
        parts.append(S)
        D = np.vstack(parts)
        return D / np.linalg.norm(D, axis=1, keepdims=True)

    @cached_property
    def outer(self) -> Polytope:
        """Outer polytope {x | dᵀx <= h_Z(d)} over :meth:`directions` (each face exact)."""
        D = self.directions()
        return Polytope(D, self.support(D), note=f"outer polytope of Z over {len(D)} directions")

    @cached_property
    def _inner(self) -> tuple[np.ndarray, np.ndarray] | None:
        """H-rep of the hull of support points (⊆ Z): a quick 'inside' test."""
        pts = self.support_points(self.directions())
        try:
            hull = ConvexHull(pts)
        except (QhullError, ValueError):
            return None
        return hull.equations[:, :-1], -hull.equations[:, -1]

    # ------------------------------------------------------------------ membership

    def distance(self, z: np.ndarray) -> np.ndarray | float:
        """∞-norm distance from z to Z (0 inside), exactly, by the LP

            dist_∞(z, Z) = max_{‖d‖₁ <= 1} dᵀz − h_Z(d)
                         = max dᵀz − Σ_i t_i  s.t.  t_i >= (1−α)⁻¹ dᵀ A_K^i w_v  ∀ i, v,

        with d = d⁺ − d⁻, d± >= 0, Σ(d⁺ + d⁻) <= 1 (the dual of the generator
        LP; ‖·‖₁ is dual to ‖·‖_∞). Solved by constraint generation: each block
        i starts with the generators that attain ±e_j, and the maximising vertex
        of every violated block is added until none is violated (finite: the
        constraint set is finite). Points inside the hull of support points are
        0 without an LP.
        """
        Z = np.asarray(z, dtype=float)
        single = Z.ndim == 1
        Z2 = np.atleast_2d(Z)
        dist = np.zeros(len(Z2))
        inner = self._inner
        todo = np.ones(len(Z2), dtype=bool)
        if inner is not None:
            Hi, hi = inner
            todo &= ~np.all(Z2 @ Hi.T <= hi, axis=1)
        for k in np.flatnonzero(todo):
            dist[k] = self._lp_distance(Z2[k])
        return float(dist[0]) if single else dist

    def contains(self, z: np.ndarray, tol: float = 1e-9) -> np.ndarray | bool:
        """Exact z ∈ Z ⊕ B_∞(tol): outside the outer polytope by more than tol is outside,
        inside the hull of support points is inside, the rest is decided by :meth:`distance`."""
        Z = np.asarray(z, dtype=float)
        single = Z.ndim == 1
        Z2 = np.atleast_2d(Z)
        out = self.outer
        result = np.zeros(len(Z2), dtype=bool)
        maybe = np.all(Z2 @ out.H.T <= out.h + tol * np.abs(out.H).sum(axis=1), axis=1)
        if maybe.any():
            result[maybe] = np.atleast_1d(self.distance(Z2[maybe])) <= tol
        return bool(result[0]) if single else result

    def _lp_distance(self, z: np.ndarray) -> float:
        return sum_of_hulls_distance(z, self.generators * self.factor)


def sum_of_hulls_distance(z: np.ndarray, G: np.ndarray) -> float:
    """∞-norm distance from z to ⊕_i conv{G[i, v] : v} (G: (s, n_v, n)), exactly.

    dist_∞(z, S) = max_{‖d‖₁ <= 1} dᵀz − h_S(d) with h_S(d) = Σ_i max_v dᵀG_iv: the LP
    max dᵀz − Σ_i t_i s.t. t_i >= dᵀ G_iv, d = d⁺ − d⁻, Σ(d⁺ + d⁻) <= 1, solved by
    constraint generation (see :meth:`MRPI.distance`). With s = 1 it is the distance to a
    V-polytope (used for W).
    """
    s, nv, n = G.shape
    active = np.zeros((s, nv), dtype=bool)
    E = np.vstack([np.eye(n), -np.eye(n)])
    active[np.arange(s)[:, None], np.einsum("jn,svn->sjv", E, G).argmax(axis=2)] = True
    c = np.r_[-z, z, np.ones(s)]  # minimise −(d⁺−d⁻)ᵀz + Σ t_i
    l1 = np.r_[np.ones(2 * n), np.zeros(s)][None, :]
    bounds = [(0, None)] * (2 * n) + [(None, None)] * s
    for _ in range(500):
        blk, ver = np.nonzero(active)
        g = G[blk, ver]  # (m, n)
        m = len(blk)
        A_ub = sp.vstack(
            [sp.hstack([sp.csr_matrix(g), sp.csr_matrix(-g), sp.csr_matrix((-np.ones(m), (np.arange(m), blk)), shape=(m, s))]),
             sp.csr_matrix(l1)],
            format="csr",
        )
        res = linprog(c, A_ub=A_ub, b_ub=np.r_[np.zeros(m), 1.0], bounds=bounds, method="highs")
        if res.status != 0:
            raise SetsError(f"membership LP failed: {res.message}")
        d = res.x[:n] - res.x[n : 2 * n]
        t = res.x[2 * n :]
        vals = np.einsum("n,svn->sv", d, G)
        best = vals.argmax(axis=1)
        viol = (vals[np.arange(s), best] > t + 1e-10) & ~active[np.arange(s), best]
        if not viol.any():
            return max(0.0, float(-res.fun))
        active[np.flatnonzero(viol), best[viol]] = True
    raise SetsError("membership LP: constraint generation did not converge")
