"""Convex polytopes in H-representation, P = {x | H x <= h}, with optional vertices.

Everything downstream needs support values rather than explicit sets, so the
central operation is the support function h_P(d) = max_{x∈P} dᵀx, vectorised
over many directions: a max over the vertices when they are known, otherwise
one HiGHS LP per direction. The other operations are the textbook ones
(Blanchini & Miani, *Set-Theoretic Methods in Control*, 2015, ch. 3;
Kvasnica et al., MPT3): linear map, Pontryagin difference by support values
(P ⊖ Q = {x | H x <= h − h_Q(H_i)}), containment, LP redundancy removal,
Chebyshev centre, emptiness/boundedness, vertex enumeration (Qhull via
scipy's HalfspaceIntersection, for plotting-size sets) and the convex hull
of a point cloud (Qhull), which first detects the cloud's affine dimension.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from tbmpc_cli.core.artifacts import check_array
from tbmpc_cli.core.errors import SetsError

#: relative singular-value threshold below which a point cloud is called flat
FLAT_TOL = 1e-9


@dataclass
class Polytope:
    """P = {x | H x <= h}. Rows are normalised (‖H_i‖₂ = 1) on construction."""

    H: np.ndarray
    h: np.ndarray
    vertices: np.ndarray | None = None
    #: how the set was obtained when that matters (e.g. a flat cloud), for reports
    note: str = ""

    def __post_init__(self) -> None:
        H = np.atleast_2d(np.asarray(self.H, dtype=float))
        h = np.asarray(self.h, dtype=float).reshape(-1)
        if H.shape[0] != h.shape[0]:
            raise SetsError(f"polytope: H has {H.shape[0]} rows but h has {h.shape[0]} entries")
        norms = np.linalg.norm(H, axis=1)
        if np.any(norms == 0):
            # 0ᵀx <= h_i: trivially true (h_i >= 0) or an empty set (h_i < 0); keep emptiness explicit
            if np.any(h[norms == 0] < 0):
                H = np.vstack([H[norms > 0], np.eye(H.shape[1])[:1], -np.eye(H.shape[1])[:1]])
                h = np.concatenate([h[norms > 0], [-1.0, -1.0]])
            else:
                H, h = H[norms > 0], h[norms > 0]
            norms = np.linalg.norm(H, axis=1)
        self.H = H / norms[:, None]
        self.h = h / norms
        if self.vertices is not None:
            self.vertices = np.atleast_2d(np.asarray(self.vertices, dtype=float))

    # ------------------------------------------------------------------ constructors

    @property
    def dim(self) -> int:
        return self.H.shape[1]

    @classmethod
    def from_box(cls, lo: Any, hi: Any) -> "Polytope":
        """The box {lo <= x <= hi} with rows [I; −I] (upper bounds first)."""
        lo, hi = np.asarray(lo, dtype=float).ravel(), np.asarray(hi, dtype=float).ravel()
        n = lo.size
        grid = np.array(np.meshgrid(*[[a, b] for a, b in zip(lo, hi)], indexing="ij")).reshape(n, -1).T
        return cls(np.vstack([np.eye(n), -np.eye(n)]), np.concatenate([hi, -lo]), vertices=np.unique(grid, axis=0))

    @classmethod
    def from_points(cls, points: Any, *, tol: float = FLAT_TOL) -> "Polytope":
        """Convex hull of a point cloud (Qhull), robust to flat clouds.

        The affine dimension r is the number of singular values of the centred
        cloud above ``tol`` times the largest. For r = n the hull is Qhull's.
        For r < n (e.g. an exact kinematic row makes residuals coplanar) the hull
        is computed in the r-dimensional affine subspace c + span(U) and lifted:
        the result is the exact (lower-dimensional) hull, with the subspace
        written as pairs of opposite inequalities N ᵀx <= Nᵀc, −Nᵀx <= −Nᵀc, and
        ``note`` says so. Such a set has no interior: the mRPI algorithm
        refuses it (Assumption 1) and an inflated W (``identification.inflate``) is the remedy.
        """
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        if pts.ndim != 2 or pts.shape[0] == 0 or not np.all(np.isfinite(pts)):
            raise SetsError("convex hull: need a non-empty (k, n) array of finite points")
        n = pts.shape[1]
        c = pts.mean(axis=0)
        # thin SVD (an m×m factor for a large cloud would cost gigabytes); its n rows of Vᵀ are a
        # complete basis whenever the cloud has at least n points
        _, sv, vt = np.linalg.svd(pts - c, full_matrices=len(pts) < n)
        scale = sv[0] if sv.size and sv[0] > 0 else 1.0
        r = int(np.sum(sv > tol * max(scale, 1e-300))) if sv.size and sv[0] > 0 else 0
        U, N = vt[:r].T, vt[r:].T  # basis of the subspace and of its orthogonal complement
        if r == n:
            H, h, verts = _qhull(pts)
            return cls(H, h, vertices=verts)
        y = (pts - c) @ U  # coordinates in the subspace
        if r == 0:
            Hs, hs, vs = np.zeros((0, 0)), np.zeros(0), np.zeros((1, 0))
        elif r == 1:
            lo, hi = y[:, 0].min(), y[:, 0].max()
            Hs, hs, vs = np.array([[1.0], [-1.0]]), np.array([hi, -lo]), np.array([[lo], [hi]])
        else:
            Hs, hs, vs = _qhull(y)
        H = np.vstack([Hs @ U.T if r else np.zeros((0, n)), N.T, -N.T])
        h = np.concatenate([hs + (Hs @ U.T @ c if r else 0.0), N.T @ c, -N.T @ c])
        verts = vs @ U.T + c if r else c[None, :]
        note = f"flat cloud: affine dimension {r} < {n}; hull taken in its subspace (no interior)"
        return cls(H, h, vertices=verts, note=note)

    # ------------------------------------------------------------------ support, membership

    def support(self, D: Any) -> np.ndarray | float:
        """h_P(d) = max_{x∈P} dᵀx for each row d of D ((k, n) -> (k,); (n,) -> float).

        A max over the vertices when they are known; otherwise one HiGHS LP per
        direction (+inf where P is unbounded in d, −inf... never: an empty P raises).
        """
        D = np.asarray(D, dtype=float)
        single = D.ndim == 1
        D2 = np.atleast_2d(D)
        if self.vertices is not None:
            vals = (D2 @ self.vertices.T).max(axis=1)
        else:
            vals = np.array([self._lp_max(d) for d in D2])
        return float(vals[0]) if single else vals

    def _lp_max(self, d: np.ndarray) -> float:
        res = linprog(-d, A_ub=self.H, b_ub=self.h, bounds=[(None, None)] * self.dim, method="highs")
        if res.status == 2:
            raise SetsError("support of an empty polytope")
        if res.status == 3:
            return float("inf")
        if res.status != 0:
            raise SetsError(f"support LP failed: {res.message}")
        return float(-res.fun)

    def contains(self, x: Any, tol: float = 1e-9) -> np.ndarray | bool:
        """x ∈ P up to ``tol`` (rows are unit-norm, so ``tol`` is a distance) for x (n,) or (k, n)."""
        X = np.asarray(x, dtype=float)
        inside = np.all(np.atleast_2d(X) @ self.H.T <= self.h + tol, axis=1)
        return bool(inside[0]) if X.ndim == 1 else inside

    def contains_set(self, other: "Polytope", tol: float = 1e-9) -> bool:
        """other ⊆ self ⇔ h_other(H_i) <= h_i for every row i of self."""
        return bool(np.all(other.support(self.H) <= self.h + tol))

    # ------------------------------------------------------------------ operations

    def linear_map(self, M: Any) -> "Polytope":
        """M P = {M x | x ∈ P}: H M⁻¹ for square invertible M, else the hull of the mapped vertices."""
        M = np.atleast_2d(np.asarray(M, dtype=float))
        verts = None if self.vertices is None else self.vertices @ M.T
        if M.shape[0] == M.shape[1] and np.linalg.cond(M) < 1e12:
            return Polytope(self.H @ np.linalg.inv(M), self.h.copy(), vertices=verts)
        base = self.vertices if self.vertices is not None else self.vertex_enumeration()
        return Polytope.from_points(base @ M.T)

    def pontryagin(self, support_values: Any) -> "Polytope":
        """P ⊖ Q given h_Q at the rows of H: {x | H x <= h − h_Q(H_i)} (exact for H-polytopes)."""
        return Polytope(self.H.copy(), self.h - np.asarray(support_values, dtype=float))

    def minus(self, other: "Polytope") -> "Polytope":
        """P ⊖ Q by the support values of Q."""
        return self.pontryagin(other.support(self.H))

    def chebyshev(self) -> tuple[np.ndarray, float]:
        """Chebyshev centre and radius: max r s.t. H_i x + r ‖H_i‖ <= h_i (one LP).

        The radius is negative for an empty set and +inf for a set containing a
        whole ball of any size (unbounded in every direction).
        """
        n = self.dim
        A = np.hstack([self.H, np.ones((self.H.shape[0], 1))])
        res = linprog(np.r_[np.zeros(n), -1.0], A_ub=A, b_ub=self.h, bounds=[(None, None)] * n + [(None, None)], method="highs")
        if res.status == 3:
            return np.zeros(n), float("inf")
        if res.status == 2:  # cannot happen (r may go negative) but keep the contract explicit
            return np.zeros(n), -float("inf")
        if res.status != 0:
            raise SetsError(f"Chebyshev LP failed: {res.message}")
        return res.x[:n], float(res.x[n])

    def is_empty(self, tol: float = 0.0) -> bool:
        """True when no point satisfies H x <= h (feasibility LP)."""
        res = linprog(np.zeros(self.dim), A_ub=self.H, b_ub=self.h + tol, bounds=[(None, None)] * self.dim, method="highs")
        return res.status == 2

    def is_bounded(self) -> bool:
        """Bounded ⇔ the recession cone {d | H d <= 0} is {0}: max ±e_j over it is 0 for every j."""
        n = self.dim
        for j in range(n):
            for sign in (1.0, -1.0):
                res = linprog(-sign * np.eye(n)[j], A_ub=self.H, b_ub=np.zeros(len(self.h)), bounds=[(-1, 1)] * n, method="highs")
                if res.status != 0 or -res.fun > 1e-9:
                    return False
        return True

    def minimal(self, tol: float = 1e-9) -> "Polytope":
        """Remove redundant rows (one LP per row, HiGHS).

        Row i is redundant when max H_i x over the other rows (with row i
        relaxed by 1) stays <= h_i + tol. Duplicate rows go first.
        """
        H, h = _dedupe_rows(self.H, self.h)
        keep = np.ones(len(h), dtype=bool)
        n = self.dim
        for i in range(len(h)):
            keep[i] = False
            A = np.vstack([H[keep], H[i]])
            b = np.concatenate([h[keep], [h[i] + 1.0]])
            res = linprog(-H[i], A_ub=A, b_ub=b, bounds=[(None, None)] * n, method="highs")
            if res.status == 2:
                raise SetsError("redundancy removal on an empty polytope")
            keep[i] = not (res.status == 0 and -res.fun <= h[i] + tol)
        return Polytope(H[keep], h[keep], vertices=self.vertices, note=self.note)

    def vertex_enumeration(self) -> np.ndarray:
        """Vertices (Qhull half-space intersection from the Chebyshev centre); for plotting-size sets."""
        if self.vertices is not None:
            return self.vertices
        centre, radius = self.chebyshev()
        if not np.isfinite(radius):
            raise SetsError("vertex enumeration of an unbounded polytope")
        if radius <= 0:
            raise SetsError("vertex enumeration needs a polytope with an interior (Chebyshev radius <= 0)")
        if self.dim == 1:
            lo = -self.h[self.H[:, 0] < 0] / -self.H[self.H[:, 0] < 0, 0]
            hi = self.h[self.H[:, 0] > 0] / self.H[self.H[:, 0] > 0, 0]
            return np.array([[lo.max()], [hi.min()]])
        try:
            hs = HalfspaceIntersection(np.hstack([self.H, -self.h[:, None]]), centre)
        except QhullError as err:
            raise SetsError(f"vertex enumeration failed in Qhull: {str(err).splitlines()[0]}") from err
        pts = hs.intersections
        return _unique_points(pts)

    # ------------------------------------------------------------------ (de)serialisation

    def to_dict(self, with_vertices: bool = True) -> dict[str, Any]:
        d: dict[str, Any] = {"H": self.H.tolist(), "h": self.h.tolist()}
        if with_vertices and self.vertices is not None:
            d["vertices"] = self.vertices.tolist()
        if self.note:
            d["note"] = self.note
        return d

    @classmethod
    def from_dict(cls, d: Any, where: str = "polytope", dim: int | None = None) -> "Polytope":
        """Parse ``{"H", "h", "vertices"?}``; errors name ``where`` (e.g. "file.json: key 'W'")."""

        def fail(msg: str) -> SetsError:
            return SetsError(f"{where}: {msg}")

        if not isinstance(d, dict) or "H" not in d or "h" not in d:
            raise fail("expected a polytope {\"H\": [[...]], \"h\": [...]}")
        H = check_array(d["H"], (None, dim), lambda m: fail(f"'H': {m}"))
        h = check_array(d["h"], (H.shape[0],), lambda m: fail(f"'h': {m}"))
        verts = None
        if d.get("vertices") is not None:
            verts = check_array(d["vertices"], (None, H.shape[1]), lambda m: fail(f"'vertices': {m}"))
            if verts.shape[0] and not np.all(verts @ H.T <= h + 1e-6 * (1 + np.abs(h))):
                raise fail("'vertices' do not satisfy H x <= h; the file is inconsistent, regenerate it")
        return cls(H, h, vertices=verts, note=str(d.get("note", "")))


# --------------------------------------------------------------------------- helpers


def _qhull(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Full-dimensional hull: merged unit facet normals, offsets and the hull vertices."""
    try:
        hull = ConvexHull(pts)
    except QhullError as err:
        raise SetsError(f"convex hull failed in Qhull: {str(err).splitlines()[0]}") from err
    H, h = _dedupe_rows(hull.equations[:, :-1], -hull.equations[:, -1])
    return H, h, pts[hull.vertices]


def _dedupe_rows(H: np.ndarray, h: np.ndarray, tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Merge rows with the same unit normal (keeping the tightest offset)."""
    norms = np.linalg.norm(H, axis=1)
    Hn, hn = H / norms[:, None], h / norms
    keys = np.round(Hn / tol) * tol
    order = np.lexsort(np.c_[keys, hn].T[::-1])
    Hs, hs, ks = Hn[order], hn[order], keys[order]
    first = np.ones(len(hs), dtype=bool)
    first[1:] = np.any(ks[1:] != ks[:-1], axis=1)
    # within a group (sorted by offset ascending) the first row is the tightest
    return Hs[first], hs[first]


def _unique_points(pts: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    scale = max(1.0, float(np.abs(pts).max()))
    keys = np.round(pts / (tol * scale))
    _, idx = np.unique(keys, axis=0, return_index=True)
    return pts[np.sort(idx)]


def spread_directions(n: int, count: int, seed: int = 0) -> np.ndarray:
    """``count`` well-spread unit directions in R^n: uniform angles (n = 2), a
    Fibonacci sphere (n = 3), seeded Gaussian samples otherwise."""
    if count <= 0:
        return np.zeros((0, n))
    if n == 1:
        return np.array([[1.0], [-1.0]])
    if n == 2:
        th = 2 * np.pi * (np.arange(count) + 0.5) / count
        return np.c_[np.cos(th), np.sin(th)]
    if n == 3:
        i = np.arange(count) + 0.5
        z = 1 - 2 * i / count
        r = np.sqrt(1 - z * z)
        phi = np.pi * (3 - np.sqrt(5)) * i
        return np.c_[r * np.cos(phi), r * np.sin(phi), z]
    D = np.random.default_rng(seed).standard_normal((count, n))
    return D / np.linalg.norm(D, axis=1, keepdims=True)
