"""The disturbance set W from identification residuals (paper eq. (11), docs/design.md §4).

W = conv{W_k}, W_k = X_{k+1} − A X_k − B U_k over the usable one-step pairs.
The hull is :meth:`Polytope.from_points` of the invariant-set engine (Qhull;
a flat cloud — e.g. an exact kinematic row — is hulled in its affine subspace
and the equalities kept as two inequalities; its ``note`` says so).

Two options, both off by default:

* ``trim_quantile`` q ∈ [0, 0.5): drop the fraction q of most extreme residuals
  before the hull. A residual's score is max_j |W_kj − median_j| / σ_j (σ_j the
  standard deviation of state j; a coordinate with σ_j = 0 does not count);
  the points scoring above the (1 − q)-quantile are dropped. W then no longer
  covers every recorded residual: a trade of guarantee for size, to be stated.
* ``inflate`` m (one value or one per state, ≥ 0): W ⊕ {‖w_j‖ ≤ m_j}, computed
  exactly as the hull of every vertex of W plus every corner of the box.

The coverage of W (how much of a new flight's disturbance it holds) and the
margin calibrated to a stated coverage are in :mod:`.coverage`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import product
from typing import Any, Sequence

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from tbmpc_cli.ident.errors import IdentError
from tbmpc_cli.ident.identify import residuals
from tbmpc_cli.core.polytope import FLAT_TOL, Polytope


@dataclass
class Disturbance:
    W: Polytope
    n_points: int  # residuals recorded
    n_used: int  # residuals hulled (after trimming)
    trim_quantile: float
    inflate: np.ndarray  # (3,)
    lo: np.ndarray  # bounding box of W
    hi: np.ndarray
    residual_lo: np.ndarray  # bounding box of the residual cloud
    residual_hi: np.ndarray
    notes: list[str] = field(default_factory=list)
    #: the coverage report of :mod:`.coverage` (None: not computed)
    coverage: dict[str, Any] | None = None

    @property
    def n_vertices(self) -> int:
        return 0 if self.W.vertices is None else len(self.W.vertices)

    @property
    def n_facets(self) -> int:
        return int(self.W.H.shape[0])

    def summary(self) -> dict[str, Any]:
        return {
            "n_points": self.n_points,
            "n_used": self.n_used,
            "n_vertices": self.n_vertices,
            "n_facets": self.n_facets,
            "trim_quantile": self.trim_quantile,
            "inflate": self.inflate.tolist(),
            "bbox": {"lo": self.lo.tolist(), "hi": self.hi.tolist()},
            "residual_bbox": {"lo": self.residual_lo.tolist(), "hi": self.residual_hi.tolist()},
            "notes": self.notes,
            **({"coverage": self.coverage} if self.coverage is not None else {}),
        }


def trim(points: np.ndarray, q: float) -> np.ndarray:
    """Drop the fraction ``q`` of most extreme points (score of the module docstring)."""
    if q <= 0:
        return points
    sigma = points.std(axis=0)
    sigma = np.where(sigma > 0, sigma, np.inf)
    score = np.max(np.abs(points - np.median(points, axis=0)) / sigma, axis=1)
    return points[score <= np.quantile(score, 1.0 - q)]


def vertex_index(points: np.ndarray) -> np.ndarray:
    """Indices of the points that are vertices of conv(points) (exact, fast for large clouds).

    Qhull in the cloud's affine span (thin SVD, the flatness threshold of
    :meth:`Polytope.from_points`): affine dimension 0 gives one point, 1 the two
    ends, ≥ 2 Qhull's vertices in the span. Should Qhull fail on a degenerate
    cloud beyond the threshold, every index is returned (a superset).
    """
    pts = np.asarray(points, dtype=float)
    c = pts.mean(axis=0)
    _, sv, vt = np.linalg.svd(pts - c, full_matrices=False)
    r = int(np.sum(sv > FLAT_TOL * sv[0])) if sv.size and sv[0] > 0 else 0
    if r == 0:
        return np.array([0])
    y = (pts - c) @ vt[:r].T
    if r == 1:
        return np.unique([int(np.argmin(y[:, 0])), int(np.argmax(y[:, 0]))])
    try:
        return np.sort(ConvexHull(y).vertices)
    except QhullError:  # degenerate beyond the threshold: let from_points decide on the whole cloud
        return np.arange(len(pts))


def hull_candidates(points: np.ndarray) -> np.ndarray:
    """A subset of ``points`` holding every vertex of their convex hull (:func:`vertex_index`;
    small clouds are returned whole). The hull itself is then taken by
    :meth:`Polytope.from_points` on this subset, which has the same affine span and hull."""
    pts = np.asarray(points, dtype=float)
    if len(pts) <= 64:
        return pts
    return pts[vertex_index(pts)]


def hull(points: np.ndarray) -> Polytope:
    """conv(points) as a :class:`Polytope` with vertices (flat clouds in their subspace, see ``note``)."""
    return Polytope.from_points(hull_candidates(points))


def _margin(inflate: float | Sequence[float] | None) -> np.ndarray:
    m = np.zeros(3) if inflate is None else np.broadcast_to(np.asarray(inflate, dtype=float), (3,)).copy()
    if not (np.all(np.isfinite(m)) and np.all(m >= 0)):
        raise IdentError(f"inflate margin {inflate}: must be finite and >= 0 (one value, or one per state)")
    return m


def check_cloud(points: np.ndarray) -> np.ndarray:
    """The residual cloud as a finite (m, 3) float array, else :class:`IdentError`."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise IdentError(f"need a cloud of residuals (m×3), got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise IdentError("the residuals contain NaN or Inf; check the model and the dataset")
    return pts


def box_corners(margin: np.ndarray) -> np.ndarray:
    """The 2ⁿ corners of the box {|w_j| <= m_j}."""
    m = np.asarray(margin, dtype=float)
    return np.array(list(product((-1.0, 1.0), repeat=len(m)))) * m


def plus_box(points: np.ndarray, margin: np.ndarray) -> np.ndarray:
    """Every point plus every corner of the box {|w_j| <= m_j}: conv of these is conv(points) ⊕ box."""
    V = np.asarray(points, dtype=float)
    return (V[:, None, :] + box_corners(margin)[None, :, :]).reshape(-1, V.shape[1])


def disturbance_from_points(
    points: np.ndarray,
    *,
    trim_quantile: float = 0.0,
    inflate: float | Sequence[float] | None = None,
    candidates: np.ndarray | None = None,
) -> Disturbance:
    """W = conv(points) with the optional trimming and inflation of the module docstring
    (``candidates``: a subset of the untrimmed points holding every vertex of their hull, when known)."""
    pts = check_cloud(points)
    if not 0.0 <= trim_quantile < 0.5:
        raise IdentError(f"trim quantile {trim_quantile:g}: must be in [0, 0.5) (the fraction of residuals dropped)")
    m = _margin(inflate)
    used = trim(pts, trim_quantile)
    notes: list[str] = []
    W = hull(used if candidates is None or trim_quantile > 0 else candidates)
    if getattr(W, "note", None):
        notes.append(str(W.note))
    if np.any(m > 0):
        V = W.vertices if W.vertices is not None else used
        W = hull(plus_box(V, m))
        notes.append(f"inflated by the box |w_j| <= [{', '.join(f'{v:.4g}' for v in m)}]")
    if trim_quantile > 0:
        notes.append(f"trimmed: {len(pts) - len(used)} of {len(pts)} residuals outside W (quantile {trim_quantile:g})")
    V = W.vertices if W.vertices is not None else used
    return Disturbance(
        W=W,
        n_points=len(pts),
        n_used=len(used),
        trim_quantile=float(trim_quantile),
        inflate=m,
        lo=V.min(axis=0),
        hi=V.max(axis=0),
        residual_lo=pts.min(axis=0),
        residual_hi=pts.max(axis=0),
        notes=notes,
    )
