"""The four checks of a validation flight (paper §5.2, docs/design.md §2 ``replay.json``).

* disturbance: W_k^m = X_{k+1} − A X_k − B U_k (11) ∈ W, for every usable pair
  (both samples checked and in the same segment);
* tube: X_k − X̄_k ∈ Z — exact membership by the LP over Z's generators
  (:meth:`tbmpc_cli.sets.mrpi.MRPI.distance`), which is what Proposition 1
  guarantees when every W_k^m ∈ W and X_0 − X̄_0 ∈ Z;
* state constraints: X_k ∈ X; input constraints: U_k ∈ U.

Every excess is the ∞-norm distance to the set in the state's own units (0
inside), so events of different checks read the same way. Membership holds
up to :data:`TOLERANCE` (rounding in the logged floats and the LP), stated in
``replay.json``.
"""

from __future__ import annotations

from typing import Callable, Mapping

import numpy as np

from tbmpc_cli.replay.data import AxisTrace, Section
from tbmpc_cli.core.tube import MRPI, sum_of_hulls_distance
from tbmpc_cli.core.polytope import Polytope

#: membership tolerance (∞-norm, state units) for rounding in logged values and LP solutions
TOLERANCE = 1e-7


def disturbances(X: np.ndarray, U: np.ndarray, A: np.ndarray, B: np.ndarray, pair: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """W_k^m of (11) for the usable pairs: ((m, 3) realisations, (m,) grid indices k)."""
    k = np.flatnonzero(pair)
    W = X[k + 1] - X[k] @ A.T - np.outer(U[k], B.ravel())
    return W, k


def polytope_distance(P: Polytope, points: np.ndarray) -> np.ndarray:
    """∞-norm distance from each point to P (0 inside): the facet test first, an exact
    LP over P's vertices only for points outside it."""
    pts = np.atleast_2d(points)
    dist = np.zeros(len(pts))
    outside = ~P.contains(pts, tol=0.0)
    if np.any(outside):
        if P.vertices is not None and P.dim > 1:
            G = P.vertices[None, :, :]
            dist[outside] = [sum_of_hulls_distance(p, G) for p in pts[outside]]
        else:  # boxes of X and U (rows [I; −I]): the ∞-distance is the largest bound violation
            dist[outside] = np.max(pts[outside] @ P.H.T - P.h, axis=1)
    return dist


def _section(axis_dists: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]], tol: float) -> Section:
    """Build a Section from per-axis (distances, grid indices, times)."""
    sec = Section()
    for axis, (dist, ks, ts) in axis_dists.items():
        sec.total += len(dist)
        bad = dist > tol
        sec.inside += int((~bad).sum())
        if len(dist):
            sec.max_excess = max(sec.max_excess, float(dist.max()))
        sec.events += [
            {"axis": axis, "k": int(k), "t": float(t), "excess": float(d)} for k, t, d in zip(ks[bad], ts[bad], dist[bad])
        ]
    sec.events.sort(key=lambda e: (e["k"], e["axis"]))
    return sec


def check_flight(
    traces: Mapping[str, AxisTrace], W: Polytope, Z: MRPI, X: Polytope, U: Polytope, tol: float = TOLERANCE
) -> dict[str, Section]:
    """The four sections of ``replay.json`` over all axes."""

    def per_axis(fn: Callable[[AxisTrace], tuple[np.ndarray, np.ndarray]]) -> Section:
        out = {}
        for axis, tr in traces.items():
            dist, ks = fn(tr)
            out[axis] = (dist, ks, tr.t[ks])
        return _section(out, tol)

    def checked(tr: AxisTrace) -> np.ndarray:
        return np.flatnonzero(tr.checked)

    return {
        "disturbance": per_axis(lambda tr: (polytope_distance(W, tr.W_meas), tr.W_k)),
        "tube": per_axis(lambda tr: (np.atleast_1d(Z.distance((tr.X - tr.Xbar)[checked(tr)])), checked(tr))),
        "state_constraints": per_axis(lambda tr: (polytope_distance(X, tr.X[checked(tr)]), checked(tr))),
        "input_constraints": per_axis(lambda tr: (polytope_distance(U, tr.U[checked(tr), None]), checked(tr))),
    }
