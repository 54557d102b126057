"""The paper's four figures of a validation flight (paper §5.2, Figs. 1–4).

* Fig. 1 (:func:`fig_disturbance`): the disturbance set W as a translucent 3-D hull
  with the flight's realisations W_k^m = X_{k+1} − A X_k − B U_k of each axis (those outside W,
  by the replay's ∞-norm test, crossed in red);
* Fig. 2 (:func:`fig_tube`): the tube Z (its outer polytope, each face an exact
  support value) with the error trajectory X_k − X̄_k of each axis;
* Fig. 3 (:func:`fig_trajectory`): the horizontal (x, y) trajectory with the
  waypoints and the flight zone (X's position bounds);
* Fig. 4 (:func:`fig_time`): position, speed, angle and input over time for one
  axis, real (X, U) and nominal (X̄, Ū), the reference, the real constraints X, U
  (solid) and the tightened ones X̄ = X ⊖ Z, Ū = U ⊖ K Z (dashed).

Every series drawn is the :class:`~tbmpc_cli.replay.data.AxisTrace` data itself
(no resampling, no smoothing), so a test can read the artists back and compare.
The figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas,
never through pyplot: headless whatever the process's backend, and no global
figure registry to leak. Hulls are drawn from Qhull (:class:`scipy.spatial.ConvexHull`)
triangles of the set's vertices (for Z: half-space intersection by
:meth:`Polytope.vertex_enumeration`).
"""

from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import MaxNLocator
from mpl_toolkits.mplot3d import Axes3D  # also registers the "3d" projection
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from scipy.spatial import ConvexHull, QhullError

from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.core.errors import TbmpcError
from tbmpc_cli.replay.checks import TOLERANCE, polytope_distance
from tbmpc_cli.replay.data import AxisTrace
from tbmpc_cli.core.tube import MRPI
from tbmpc_cli.core.polytope import Polytope

FORMATS = ("png", "svg")
STATE_LABELS = ("position [m]", "speed [m/s]", "angle [rad]")
AXIS_STYLE = {"x": {"color": "tab:blue", "marker": "o"}, "y": {"color": "tab:orange", "marker": "^"}}
DPI = 110


class FigureError(TbmpcError):
    """The figures cannot be drawn from the given data (exit 2)."""


def _new_figure(size: tuple[float, float]) -> Figure:
    fig = Figure(figsize=size, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _style(axis: str, i: int) -> dict[str, str]:
    fallback = ("tab:green", "s") if i % 2 == 0 else ("tab:purple", "D")
    s = AXIS_STYLE.get(axis, {"color": fallback[0], "marker": fallback[1]})
    return dict(s)


def hull_triangles(points: np.ndarray) -> np.ndarray | None:
    """The boundary triangles (m, 3, 3) of conv(points) (Qhull), or None for a flat or tiny cloud."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4:
        return None
    try:
        hull = ConvexHull(pts)
    except (QhullError, ValueError):
        return None
    return pts[hull.simplices]


def _set_3d(fig: Figure, vertices: np.ndarray, name: str, color: str) -> Axes3D:
    """A 3-D axes with conv(vertices) as a translucent hull (its vertices alone when it is flat)."""
    ax = fig.add_subplot(projection="3d")
    tri = hull_triangles(vertices)
    if tri is not None:
        coll = Poly3DCollection(tri, alpha=0.18, facecolor=color, edgecolor=color, linewidths=0.25, label=name)
        coll.set_gid("set")
        ax.add_collection3d(coll)
    else:  # no interior: show the vertices instead of a hull
        ax.scatter(*vertices.T, color=color, marker=".", s=8, label=f"{name} (vertices; flat set)", gid="set")
    return ax


def _limits_3d(ax, clouds: Sequence[np.ndarray]) -> None:
    pts = np.vstack([c for c in clouds if c.size])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.06 * np.maximum(hi - lo, 1e-12)
    ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
    ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
    ax.set_zlim(lo[2] - pad[2], hi[2] + pad[2])


def _label_3d(ax, prefix: str) -> None:
    for a in (ax.xaxis, ax.yaxis, ax.zaxis):
        a.set_major_locator(MaxNLocator(4))
        a.get_major_formatter().set_powerlimits((-4, 4))
        a.set_tick_params(labelsize=7)
    ax.set_xlabel(f"{prefix} position [m]", labelpad=8)
    ax.set_ylabel(f"{prefix} velocity [m/s]", labelpad=8)
    ax.set_zlabel(f"{prefix} angle [rad]", labelpad=12)
    ax.set_box_aspect(None, zoom=0.88)


def _mark_outside(ax, pts: np.ndarray, name: str, gid: str) -> None:
    """Red crosses on the points outside the set (the replay's events), when there are any."""
    if len(pts):
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=60, marker="x", color="red", linewidths=1.5,
                   depthshade=False, label=f"outside {name} ({len(pts)})", gid=gid)


def fig_disturbance(W: Polytope, traces: Mapping[str, AxisTrace], tol: float = TOLERANCE) -> Figure:
    """Fig. 1: W (translucent hull of its vertices) and each axis's realisations W_k^m (``W_meas``);
    realisations farther than ``tol`` (∞-norm, the replay's test) from W are crossed in red."""
    fig = _new_figure((6.8, 5.6))
    V = W.vertex_enumeration()
    ax = _set_3d(fig, V, "W", "tab:gray")
    clouds = [V]
    for i, (axis, tr) in enumerate(traces.items()):
        w = np.asarray(tr.W_meas, dtype=float).reshape(-1, 3)
        st = _style(axis, i)
        ax.scatter(w[:, 0], w[:, 1], w[:, 2], s=7, depthshade=False, label=f"W_k^m, axis {axis} ({len(w)})",
                   gid=f"W_meas_{axis}", **st)
        clouds.append(w)
    both = np.vstack(clouds[1:]) if len(clouds) > 1 else np.zeros((0, 3))
    _mark_outside(ax, both[polytope_distance(W, both) > tol] if len(both) else both, "W", "outside_W")
    _limits_3d(ax, clouds)
    _label_3d(ax, "w")
    ax.set_title("Fig. 1: disturbance set W and the flight's realisations")
    ax.legend(loc="upper left", fontsize=8)
    return fig


def fig_tube(Z: Polytope, traces: Mapping[str, AxisTrace], tube: MRPI | None = None, tol: float = TOLERANCE) -> Figure:
    """Fig. 2: Z (outer polytope, vertices by half-space intersection) and the error X_k − X̄_k of each axis
    (controlled samples only). With ``tube`` (the exact set, :meth:`TubeDesign.tube`), errors
    farther than ``tol`` from it (exact ∞-norm distance, the replay's test) are crossed in red."""
    fig = _new_figure((6.8, 5.6))
    try:
        V = Z.vertex_enumeration()
    except TbmpcError as err:
        raise FigureError(f"Fig. 2: cannot enumerate the vertices of Z ({err})") from err
    ax = _set_3d(fig, V, "Z", "tab:green")
    clouds = [V]
    for i, (axis, tr) in enumerate(traces.items()):
        e = tr.tube_error
        e = e[np.all(np.isfinite(e), axis=1)]
        st = _style(axis, i)
        ax.plot(e[:, 0], e[:, 1], e[:, 2], color=st["color"], lw=0.6, alpha=0.6, gid=f"error_line_{axis}")
        ax.scatter(e[:, 0], e[:, 1], e[:, 2], s=5, depthshade=False, label=f"X − X̄, axis {axis}",
                   gid=f"error_{axis}", **st)
        clouds.append(e)
    if tube is not None and len(clouds) > 1:
        errs = np.vstack(clouds[1:])
        _mark_outside(ax, errs[np.atleast_1d(tube.distance(errs)) > tol] if len(errs) else errs, "Z", "outside_Z")
    _limits_3d(ax, clouds)
    _label_3d(ax, "error")
    ax.set_title("Fig. 2: tube Z and the error trajectory X − X̄")
    ax.legend(loc="upper left", fontsize=8)
    return fig


def waypoints(rx: np.ndarray, ry: np.ndarray) -> np.ndarray:
    """The successive waypoints (n, 2): the finite (r_x, r_y) pairs where either reference changes
    (consecutive duplicates removed; the first one included)."""
    R = np.c_[np.asarray(rx, dtype=float), np.asarray(ry, dtype=float)]
    R = R[np.all(np.isfinite(R), axis=1)]
    if len(R) == 0:
        return R
    change = np.r_[True, np.any(R[1:] != R[:-1], axis=1)]
    return R[change]


def _bounds(S: Polytope) -> tuple[np.ndarray, np.ndarray]:
    """Per-coordinate bounds of S: −h_S(−e_j) and h_S(e_j) (exact for a box)."""
    n = S.dim
    return -np.asarray(S.support(-np.eye(n))), np.asarray(S.support(np.eye(n)))


def fig_trajectory(traces: Mapping[str, AxisTrace], X: Polytope | None = None, Xbar: Polytope | None = None) -> Figure:
    """Fig. 3: the (x, y) trajectory (X[:, 0] of axes x and y), the waypoints, and the flight zone:
    X's position bounds as a rectangle (and X̄'s, dashed, when given)."""
    if "x" not in traces or "y" not in traces:
        raise FigureError(f"Fig. 3 needs both axes x and y; the replay has {sorted(traces)}")
    tx, ty = traces["x"], traces["y"]
    if len(tx.t) != len(ty.t) or not np.allclose(tx.t, ty.t):
        raise FigureError("Fig. 3: axes x and y are not on the same time grid")
    fig = _new_figure((6.4, 6.0))
    ax = fig.add_subplot()
    ax.plot(tx.X[:, 0], ty.X[:, 0], color="tab:blue", lw=1.0, label="trajectory", gid="trajectory")
    wp = waypoints(np.where(tx.controlled, tx.reference, np.nan), np.where(ty.controlled, ty.reference, np.nan))
    ax.plot(wp[:, 0], wp[:, 1], ls="none", marker="*", ms=12, color="tab:red", label="waypoints", gid="waypoints")
    order: dict[tuple[float, float], list[str]] = {}
    for i, (px, py) in enumerate(wp):  # the visiting order, one label per place (waypoints are revisited)
        order.setdefault((float(px), float(py)), []).append(str(i + 1))
    for (px, py), idx in order.items():
        ax.annotate(", ".join(idx), (px, py), textcoords="offset points", xytext=(6, 6), fontsize=8, color="tab:red")
    for S, name, ls in ((X, "flight zone X", "-"), (Xbar, "tightened X̄", "--")):
        if S is None:
            continue
        lo, hi = _bounds(S)
        rect = Rectangle((lo[0], lo[0]), hi[0] - lo[0], hi[0] - lo[0], fill=False, ls=ls, lw=1.2,
                         edgecolor="black" if ls == "-" else "tab:gray", label=name, gid=name.split()[-1])
        ax.add_patch(rect)
    ax.set_xlabel("x position [m]")
    ax.set_ylabel("y position [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("Fig. 3: horizontal trajectory and waypoints")
    return fig


def _hlines(ax, t: np.ndarray, lo: float, hi: float, ls: str, color: str, label: str, gid: str) -> None:
    span = [float(t[0]), float(t[-1])] if len(t) else [0.0, 1.0]
    ax.plot(span, [hi, hi], ls=ls, color=color, lw=1.0, label=label, gid=f"{gid}_hi")
    ax.plot(span, [lo, lo], ls=ls, color=color, lw=1.0, gid=f"{gid}_lo")


def fig_time(trace: AxisTrace, art: TubeDesign, axis: str = "x") -> Figure:
    """Fig. 4 for one axis: 4 stacked panels over t — position (with the reference), speed, angle,
    input; real X, U (solid) and nominal X̄, Ū (NaN where the controller was not running), the real
    constraints X, U and the tightened X̄, Ū (dashed)."""
    fig = _new_figure((7.2, 8.4))
    axs = fig.subplots(4, 1, sharex=True)
    t = np.asarray(trace.t, dtype=float)
    nominal = np.asarray(trace.Xbar, dtype=float).copy()
    nominal[~trace.controlled] = np.nan
    ubar = np.where(trace.controlled, trace.Ubar, np.nan)
    x_lo, x_hi = _bounds(art.X)
    xb_lo, xb_hi = _bounds(art.Xbar)
    u_lo, u_hi = _bounds(art.U)
    ub_lo, ub_hi = _bounds(art.Ubar)
    for j in range(3):
        ax = axs[j]
        ax.plot(t, trace.X[:, j], color="tab:blue", lw=1.0, label="X (real)", gid=f"X{j}")
        ax.plot(t, nominal[:, j], color="tab:orange", lw=1.0, label="X̄ (nominal)", gid=f"Xbar{j}")
        if j == 0:
            ref = np.where(trace.controlled, trace.reference, np.nan)
            ax.plot(t, ref, color="tab:red", lw=0.9, ls=":", drawstyle="steps-post", label="reference X_r", gid="reference")
        _hlines(ax, t, x_lo[j], x_hi[j], "-", "black", "X", f"X{j}_bound")
        _hlines(ax, t, xb_lo[j], xb_hi[j], "--", "tab:gray", "X̄", f"Xbar{j}_bound")
        ax.set_ylabel(STATE_LABELS[j])
        ax.grid(alpha=0.3)
    ax = axs[3]
    ax.plot(t, trace.U, color="tab:blue", lw=1.0, label="U (applied)", gid="U")
    ax.plot(t, ubar, color="tab:orange", lw=1.0, label="Ū (nominal)", gid="Ubar")
    _hlines(ax, t, float(u_lo[0]), float(u_hi[0]), "-", "black", "U", "U_bound")
    _hlines(ax, t, float(ub_lo[0]), float(ub_hi[0]), "--", "tab:gray", "Ū", "Ubar_bound")
    ax.set_ylabel("input [-]")
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=7, ncol=3)
    axs[3].legend(loc="upper right", fontsize=7, ncol=4)
    axs[0].set_title(f"Fig. 4: axis {axis}, real and nominal states and inputs with the constraints")
    fig.align_ylabels(axs)
    fig.tight_layout()
    return fig


def _projection(V: np.ndarray, dims: tuple[int, int]) -> np.ndarray:
    """The vertices of the projection of conv(V) on two coordinates, in hull order."""
    P = V[:, list(dims)]
    try:
        return P[ConvexHull(P).vertices]
    except QhullError:
        return P


def fig_terminal_sets(Xbar: Polytope, Xf0: Polytope, omega: Polytope, waypoints: tuple[float, float]) -> Figure:
    """The terminal sets of the two laws on (position, speed) and (position, angle): the projection of
    the tracking set Ω_t on x̄ (over every admissible θ) beside the paper law's X̄f(0), inside X̄, with the
    admissible waypoint range of the tracking law on the position axis."""
    fig = _new_figure((10.0, 4.2))
    Vo = omega.vertex_enumeration()[:, :3]
    Vf = Xf0.vertex_enumeration()
    lo, hi = _bounds(Xbar)
    for i, dim in enumerate((1, 2)):
        ax = fig.add_subplot(1, 2, i + 1)
        ax.add_patch(Rectangle((lo[0], lo[dim]), hi[0] - lo[0], hi[dim] - lo[dim], fill=False, ls="--",
                               color="grey", label="X̄", gid="Xbar"))
        po = _projection(Vo, (0, dim))
        ax.fill(po[:, 0], po[:, 1], color="tab:green", alpha=0.35, label="Ω_t projected on x̄ (tracking)", gid="omega_t")
        pf = _projection(Vf, (0, dim))
        ax.fill(pf[:, 0], pf[:, 1], color="tab:blue", alpha=0.55, label="X̄f(0) (paper law, λ = 1)", gid="xf0")
        ax.plot(list(waypoints), [0.0, 0.0], color="black", lw=3, label="admissible waypoints", gid="waypoints")
        ax.set_xlabel(STATE_LABELS[0])
        ax.set_ylabel(STATE_LABELS[dim])
        ax.grid(True, alpha=0.3)
        if i == 0:
            fig.legend(loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle("Terminal sets of the two laws")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig


def figure_makers(traces: Mapping[str, AxisTrace], art: TubeDesign) -> dict[str, Callable[[], Figure]]:
    """Figs. 1–4 of the replay, by file stem (``fig1_disturbance``, ``fig2_tube``, ``fig3_trajectory``,
    ``fig4_<axis>``), each drawn when called (the stage saves and clears them one by one). Fig. 3
    needs both axes and is left out (not an error) when the replay has one axis only."""
    if not traces:
        raise FigureError("no axis to draw: the replay produced no trace")
    makers: dict[str, Callable[[], Figure]] = {
        "fig1_disturbance": lambda: fig_disturbance(art.W, traces),
        "fig2_tube": lambda: fig_tube(art.Z, traces, art.mrpi),
    }
    if "x" in traces and "y" in traces:
        makers["fig3_trajectory"] = lambda: fig_trajectory(traces, art.X, art.Xbar)
    for axis, tr in traces.items():
        makers[f"fig4_{axis}"] = lambda tr=tr, axis=axis: fig_time(tr, art, axis)
    return makers
