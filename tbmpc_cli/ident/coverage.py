"""The coverage of W, and W calibrated to a stated coverage (README: `tbmpc hull`).

W = conv{W_k} is the hull of a finite sample of residuals (paper (11)); a new
flight has residuals outside it, and the tube's guarantee holds only while
every W_k lies in W. ``tbmpc hull`` states how much of a new flight W is
expected to miss (``disturbance.json`` key ``coverage``) by three estimates:

* **leave-one-out** ``loo_outside``: the fraction of residuals outside the hull
  of the others. A residual is outside conv(others) exactly when it is a vertex
  (extreme point) of conv(all) and has no duplicate, so this fraction is the
  number of hull vertices over n. It is Efron's identity (B. Efron, "The convex
  hull of a random set of points", Biometrika 52, 1965): for n exchangeable
  points E[V_n]/n = P(X_n ∉ conv(X_1, …, X_{n−1})), the chance that one more
  residual falls outside the hull of n − 1. ``loo_outside_W`` is the same for
  the W written (the hull of the others ⊕ its margin box), counted exactly with
  two onion layers: conv(P ∖ {v}) = conv((V₁ ∖ {v}) ∪ V₂), V₁ the vertices of
  conv(P), V₂ those of conv(P ∖ V₁) (not stated for a trimmed W).
  Residuals are correlated in time, so leave-one-out is optimistic.
* **block** ``block``: leave one log out (the logs a dataset was ingested
  from), else one segment, else one of five contiguous blocks; every held-out
  block is tested against W made the same way (trimming, margin) from the
  other blocks. ``predicted_outside`` is its fraction outside the W written.
* **holdout** ``holdout``: residuals of other datasets or logs under the same
  model (held-out flights of ``tbmpc hull``), never used to build or calibrate W;
  counted on the axes W is made from that the holdout has (``holdout.axes``; an
  axis left out either way is stated in the notes).

Each figure is also given for the plain hull (no margin), ``plain_outside``.

**Calibration** (``identification.coverage: p``, also an option of ``tbmpc hull``):
W_θ = conv{W_k} ⊕ θ·D·B∞, a *scaled box*, D = diag(σ_j) with σ_j the standard
deviation of state j's residuals (the box's shape; its size θ ≥ 0 is what is
cross-validated), and θ the smallest value whose block coverage reaches p.
The chosen margin m = θσ is written as ``inflate`` (so ``identification.inflate: m`` rebuilds
the same W) and under ``coverage.inflation``. A scaled box rather than offsets
along the hull's own facet normals because: the result is a margin of the same
family as the explicit ``inflate`` override; W_θ stays an exact V-polytope (the
hull of W's vertices ⊕ the box corners), which Z's support values and
``sets.json`` use, where pushed facets would need a vertex enumeration of a
polytope whose facets change with θ; a flat cloud gets an interior; and the
distance of a held-out residual to W_θ has a closed form, so one pass gives
the whole curve θ ↦ coverage.

Distance: θ(w) = min{θ ≥ 0 | w ∈ W ⊕ θB} = min_{u∈W} ‖D⁻¹(w − u)‖_∞. For θ > 0 the
facet normals of W ⊕ θB are those of W ⊕ B (the normal fan of a Minkowski sum
is the common refinement of the summands' fans: G. Ziegler, *Lectures on
Polytopes*, Prop. 7.12), hence θ(w) = max(0, max_F (n_Fᵀw − h_W(n_F)) / h_B(n_F))
over the facets F of the Qhull hull of W's vertices ⊕ B's corners, with
h_B(n) = Σ_j σ_j |n_j|. (The tests compare it with the HiGHS LP distance of
:func:`tbmpc_cli.core.tube.sum_of_hulls_distance`.) With d_(1) ≥ d_(2) ≥ … the
held-out distances and k = ⌊(1 − p) n⌋ misses allowed, θ = d_(k+1) (0 when at
most k are positive): then at most k residuals have d > θ. W is finally built
on all the data, a superset of every fold's, so the margin errs on the safe side.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from tbmpc_cli.ident.errors import IdentError
from tbmpc_cli.ident.hull import (
    Disturbance,
    _margin,
    check_cloud,
    disturbance_from_points,
    hull,
    hull_candidates,
    plus_box,
    trim,
    vertex_index,
)
from tbmpc_cli.ident.identify import residuals
from tbmpc_cli.core.model import LinearModel
from tbmpc_cli.logs.dataset import Dataset
from tbmpc_cli.core.polytope import Polytope

#: a residual is outside W when it violates a (unit-norm) facet by more than this [state units]
TOL = 1e-12
#: contiguous blocks a single segment is cut into for the block estimate
N_BLOCKS = 5


# --------------------------------------------------------------------------- folds


def pair_groups(ds: Dataset, axes: Sequence[str]) -> tuple[np.ndarray, str]:
    """Fold labels of the usable pairs in the order of :meth:`Dataset.pairs` (axes stacked), and what a
    fold is: ``"log"`` (``dataset.json``'s segment → source map, two or more logs), else ``"segment"``,
    else ``"block"`` (N_BLOCKS contiguous blocks of the one segment). Both axes of a time step share a fold."""
    k = np.flatnonzero(ds.pair_mask())
    seg = ds.segment[k]
    by, labels = "block", np.minimum(np.arange(len(k)) * N_BLOCKS // max(len(k), 1), N_BLOCKS - 1)
    if len(np.unique(seg)) >= 2:
        by, labels = "segment", seg.astype(np.int64)
        source = _segment_sources(ds)
        if source is not None and all(int(s) in source for s in np.unique(seg)):
            logs = np.array([source[int(s)] for s in seg], dtype=np.int64)
            if len(np.unique(logs)) >= 2:
                by, labels = "log", logs
    return np.tile(labels, len(axes)), by


def _segment_sources(ds: Dataset) -> dict[int, int] | None:
    """segment id → log index from ``dataset.json`` ``segments`` (None when absent or malformed)."""
    raw = ds.meta.get("segments") if isinstance(ds.meta, dict) else None
    if not isinstance(raw, list):
        return None
    out = {}
    for s in raw:
        if not (isinstance(s, dict) and isinstance(s.get("id"), int) and isinstance(s.get("source"), int)):
            return None
        out[s["id"]] = s["source"]
    return out


# --------------------------------------------------------------------------- distances, counts


def box_shape(points: np.ndarray) -> np.ndarray:
    """σ_j of each state's residuals (floored at 1e-9 of the largest; all ones for a single point)."""
    sigma = np.asarray(points, dtype=float).std(axis=0)
    top = float(sigma.max())
    return np.ones_like(sigma) if top <= 0 else np.maximum(sigma, 1e-9 * top)


def _dot(points: np.ndarray, H: np.ndarray) -> np.ndarray:
    """points @ H.T for a handful of columns by elementwise products: a tall-thin product through
    a multi-threaded BLAS stalls on a loaded machine, and this runs once per fold of every sweep cell."""
    out = points[:, :1] * H[:, 0]
    for j in range(1, H.shape[1]):
        out += points[:, j : j + 1] * H[:, j]
    return out


def box_distance(V: np.ndarray, points: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """min_{u ∈ conv V} ‖D⁻¹(w − u)‖_∞ for each row w of ``points``, D = diag(shape) (module docstring)."""
    V = np.atleast_2d(np.asarray(V, dtype=float))
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    if len(pts) == 0:
        return np.zeros(0)
    d = np.zeros(len(pts))
    P = Polytope.from_points(V)
    out = np.any(_dot(pts, P.H) > P.h, axis=1)  # inside conv V: 0
    if not out.any():
        return d
    half = 0.5 * (V.max(axis=0) - V.min(axis=0))
    c = float(np.mean(half / shape)) or 1.0  # a box of W's size: a well-conditioned hull for Qhull
    H = Polytope.from_points(plus_box(V, c * shape)).H
    hW = (H @ V.T).max(axis=1)
    hB = np.abs(H) @ shape
    d[out] = np.maximum(0.0, ((_dot(pts[out], H) - hW) / hB).max(axis=1))
    return d


def construct(points: np.ndarray, trim_quantile: float, margin: np.ndarray) -> Polytope:
    """W made from ``points`` as :func:`disturbance_from_points` makes it (without its report)."""
    V = hull_candidates(trim(points, trim_quantile))
    if np.any(margin > 0):
        V = plus_box(V, margin)
    return hull(V)


def outside(W: Polytope, points: np.ndarray) -> np.ndarray:
    """Residuals outside W (a facet violated by more than :data:`TOL`)."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    return np.any(_dot(pts, W.H) > W.h + TOL, axis=1) if len(pts) else np.zeros(0, dtype=bool)


def loo_outside_count(points: np.ndarray, margin: np.ndarray | None = None) -> int:
    """How many points lie outside conv(the others) ⊕ {|w_j| <= m_j}, exactly (module docstring).

    Without a margin: the vertices of conv(points) that have no duplicate (Efron's identity).
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) < 2:
        return len(pts)
    v1 = vertex_index(pts)
    m = np.zeros(pts.shape[1]) if margin is None else np.asarray(margin, dtype=float)
    if not np.any(m > 0):
        _, inverse, counts = np.unique(pts, axis=0, return_inverse=True, return_counts=True)
        return int(np.sum(counts[inverse.ravel()[v1]] == 1))
    rest = np.delete(pts, v1, axis=0)
    layer2 = rest[vertex_index(rest)] if len(rest) else rest[:0]
    n_out = 0
    for i in range(len(v1)):
        others = np.vstack([pts[np.delete(v1, i)], layer2])
        W = hull(plus_box(others, m))
        n_out += int(outside(W, pts[v1[i]])[0])
    return n_out


def calibrate(distances: np.ndarray, p: float) -> float:
    """The smallest θ with at most ⌊(1 − p) n⌋ of ``distances`` above it (module docstring)."""
    d = np.sort(np.asarray(distances, dtype=float))[::-1]
    k = int(np.floor((1.0 - p) * len(d) + 1e-9))
    return 0.0 if k >= len(d) else float(d[k])


def _fraction(k: int, n: int) -> float | None:
    return k / n if n else None


def _counts(n: int, out_W: int, out_plain: int) -> dict[str, Any]:
    return {"n": n, "outside": out_W, "outside_fraction": _fraction(out_W, n),
            "plain_outside": out_plain, "plain_outside_fraction": _fraction(out_plain, n)}


# --------------------------------------------------------------------------- W with its coverage


def disturbance_with_coverage(
    points: np.ndarray,
    labels: np.ndarray | None = None,
    by: str = "block",
    *,
    trim_quantile: float = 0.0,
    inflate: float | Sequence[float] | None = None,
    coverage: float | None = None,
    holdout: np.ndarray | None = None,
    report: bool = True,
) -> Disturbance:
    """W of ``points`` (trimmed, inflated by ``inflate`` or by the margin calibrated to ``coverage``)
    with its coverage report (module docstring). ``labels``: the fold of each point (:func:`pair_groups`);
    ``holdout``: residuals never used for W. ``report=False`` (the sweep) only calibrates."""
    pts = check_cloud(points)
    if coverage is not None:
        if not 0.0 < coverage <= 1.0:
            raise IdentError(f"coverage {coverage:g}: must be in (0, 1] (the fraction of held-out residuals in W)")
        if np.any(_margin(inflate) > 0):
            raise IdentError("give either a coverage (a calibrated margin) or an inflate margin (an explicit one), not both")
    if not 0.0 <= trim_quantile < 0.5:
        raise IdentError(f"trim quantile {trim_quantile:g}: must be in [0, 0.5) (the fraction of residuals dropped)")
    folds = []
    if labels is not None:
        labels = np.asarray(labels)
        if labels.shape != (len(pts),):
            raise IdentError(f"fold labels: {labels.shape} for {len(pts)} residuals")
        folds = [labels == g for g in np.unique(labels)]
    if len(folds) < 2:
        folds = []
        if coverage is not None:
            raise IdentError(f"a coverage of {coverage:g} is calibrated by leaving out one log, segment or block; "
                             "these residuals come with no folds (pass a dataset)")
    if trim_quantile > 0:
        train = [hull_candidates(trim(pts[~f], trim_quantile)) for f in folds]
        candidates = None
    else:  # conv(P ∖ F_g) = conv(∪_{h≠g} vertices of conv F_h): one Qhull per fold, not per training set
        fold_v = [hull_candidates(pts[f]) for f in folds]
        train = [hull_candidates(np.vstack([v for h, v in enumerate(fold_v) if h != g])) for g in range(len(folds))]
        candidates = hull_candidates(np.vstack(fold_v)) if folds else None
    shape = box_shape(pts)
    theta = None
    if coverage is not None:
        d = np.zeros(len(pts))
        for f, V in zip(folds, train):
            d[f] = box_distance(V, pts[f], shape)
        theta = calibrate(d, coverage)
        margin = theta * shape
    else:
        margin = _margin(inflate)
    dist = disturbance_from_points(pts, trim_quantile=trim_quantile, inflate=margin, candidates=candidates)
    if coverage is not None:
        dist.notes.append(f"calibrated to a coverage of {coverage:g} (leave one {by} out): box margin "
                          f"θ·σ = {theta:.4g}·σ = [{', '.join(f'{v:.4g}' for v in margin)}]")
    if not report:
        return dist
    rep: dict[str, Any] = {"n": len(pts), "tolerance": TOL}
    n_vert = loo_outside_count(pts)
    rep["loo_vertices"] = n_vert
    rep["loo_outside"] = n_vert / len(pts)
    if trim_quantile > 0:
        rep["loo_outside_W"] = None
    else:
        rep["loo_outside_W"] = rep["loo_outside"] if not np.any(margin > 0) else loo_outside_count(pts, margin) / len(pts)
    if folds:
        out_W = out_plain = 0
        for f, V in zip(folds, train):
            plain_f = hull(V)
            W_f = hull(plus_box(V, margin)) if np.any(margin > 0) else plain_f
            out_W += int(outside(W_f, pts[f]).sum())
            out_plain += int(outside(plain_f, pts[f]).sum())
        rep["block"] = {"by": by, "folds": len(folds), **_counts(len(pts), out_W, out_plain)}
    else:
        rep["block"] = None
    rep["predicted_outside"] = rep["block"]["outside_fraction"] if folds else rep["loo_outside_W"]
    if holdout is not None:
        hp = check_cloud(holdout)
        plain = construct(pts, trim_quantile, np.zeros(3))
        rep["holdout"] = _counts(len(hp), int(outside(dist.W, hp).sum()), int(outside(plain, hp).sum()))
    else:
        rep["holdout"] = None
    rep["target"] = coverage
    rep["inflation"] = (
        {"method": "scaled box", "shape": shape.tolist(), "theta": theta, "margin": margin.tolist()}
        if coverage is not None
        else ({"method": "explicit box", "margin": margin.tolist()} if np.any(margin > 0) else None)
    )
    dist.coverage = rep
    return dist


def disturbance_set(
    ds: Dataset,
    model: LinearModel,
    axes: Sequence[str],
    *,
    trim_quantile: float = 0.0,
    inflate: float | Sequence[float] | None = None,
    coverage: float | None = None,
    holdout: Dataset | None = None,
) -> Disturbance:
    """W of ``model`` on the usable pairs of ``ds`` (pooled ``axes``) with its coverage report; ``holdout``:
    a dataset whose residuals under the same model are counted, never used for W."""
    where = str(ds.path or "dataset")
    if abs(model.tau - ds.tau) > 1e-9 * max(1.0, ds.tau):
        raise IdentError(f"{where}: sampled at τ = {ds.tau:g} s but the model has tau = {model.tau:g} s; use matching files")
    Wk = residuals(ds, axes, model.A, model.B)
    if len(Wk) < 4:
        raise IdentError(f"{where}: only {len(Wk)} usable one-step pairs; a disturbance set needs many more")
    labels, by = pair_groups(ds, axes)
    held = None
    if holdout is not None:
        hwhere = str(holdout.path or "holdout dataset")
        if abs(model.tau - holdout.tau) > 1e-9 * max(1.0, holdout.tau):
            raise IdentError(f"{hwhere}: sampled at τ = {holdout.tau:g} s but the model has tau = {model.tau:g} s")
        h_axes = [a for a in axes if a in holdout.X]
        if not h_axes:
            raise IdentError(f"{hwhere}: none of the axes {list(axes)} is in the holdout data (it has {', '.join(holdout.axes)})")
        if not holdout.pair_mask().any():
            raise IdentError(f"{hwhere}: the holdout data have no usable one-step pairs (every sample flagged?)")
        held = residuals(holdout, h_axes, model.A, model.B)
    dist = disturbance_with_coverage(Wk, labels, by, trim_quantile=trim_quantile, inflate=inflate,
                                     coverage=coverage, holdout=held)
    if holdout is not None and dist.coverage is not None:
        dist.coverage["holdout"]["axes"] = h_axes
        missing = [a for a in axes if a not in h_axes]
        unused = [a for a in holdout.axes if a not in axes]
        if missing:
            dist.notes.append(f"holdout: {hwhere} has no data for axis {', '.join(missing)}; its residuals are "
                              f"counted on axis {', '.join(h_axes)} only")
        if unused:
            dist.notes.append(f"holdout: axis {', '.join(unused)} of {hwhere} not counted: W is made from axis "
                              f"{', '.join(axes)} only")
    return dist
