"""The paper's four figures of a validation flight (paper §5.2, Figs. 1–4).

* Fig. 1 (:func:`fig_disturbance`): the disturbance set W projected on (position,
  velocity) and (velocity, angle), with the flight's realisations W_k^m = X_{k+1} − A X_k − B U_k
  of each axis (those outside W, by the replay's ∞-norm test in 3-D, crossed in red), in
  milli-units where W is small (:func:`state_scales`), tick labels without offset or exponent;
* Fig. 2 (:func:`fig_tube`): the tube Z (its outer polytope, each face an exact
  support value) on the same two projections with the error trajectory X_k − X̄_k of each axis;
* Fig. 3 (:func:`fig_trajectory`): the horizontal (x, y) trajectory with the
  waypoints and the flight zone (X's position bounds);
* Fig. 4 (:func:`fig_time`): position, speed, angle and input over time for one
  axis, real (X, U) and nominal (X̄, Ū), the reference, the real constraints X, U
  (solid) and the tightened ones X̄ = X ⊖ Z, Ū = U ⊖ K Z (dashed).

Every series drawn is the :class:`~tbmpc_cli.replay.data.AxisTrace` data itself
(no resampling, no smoothing), so a test can read the artists back and compare.
The figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas,
never through pyplot: headless whatever the process's backend, and no global
figure registry to leak. A set's projection is the Qhull (:class:`scipy.spatial.ConvexHull`)
hull of its projected vertices (for Z: vertices by half-space intersection,
:meth:`Polytope.vertex_enumeration`). Legends sit outside the axes, so that they cover
no constraint line or data.
"""

from __future__ import annotations

from typing import Callable, Mapping

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import MaxNLocator, ScalarFormatter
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


#: the 2-D projections of Figs. 1–2: (position, velocity) and (velocity, angle)
PROJECTIONS = ((0, 1), (1, 2))
#: names and units of the three states, and their milli-units (a set whose extent is below 0.05 of the unit)
STATE_NAMES = ("position", "velocity", "angle")
UNITS = (("m", "mm"), ("m/s", "mm/s"), ("rad", "mrad"))


def state_scales(points: np.ndarray) -> list[tuple[float, str]]:
    """Per state, the factor the figures multiply by and its unit: milli-units (× 1000) when every |value|
    of ``points`` (the set's vertices) is below 0.05 of the unit, so that tick labels read without an
    exponent or offset (W's residuals are 1e-4 m); else the unit itself."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    out = []
    for j in range(3):
        small = pts.size > 0 and float(np.max(np.abs(pts[:, j]))) < 0.05
        out.append((1e3, UNITS[j][1]) if small else (1.0, UNITS[j][0]))
    return out


def _plain_ticks(ax) -> None:
    """Tick labels as plain numbers: no offset ("+1.8"), no multiplier ("1e−4") above the axis."""
    for a in (ax.xaxis, ax.yaxis):
        fmt = ScalarFormatter(useOffset=False)
        fmt.set_scientific(False)
        a.set_major_formatter(fmt)
        a.set_major_locator(MaxNLocator(5))


def _projected_set(ax, vertices: np.ndarray, dims: tuple[int, int], scale: np.ndarray, name: str, color: str) -> None:
    """The projection of conv(vertices) on ``dims`` as a translucent polygon (its hull in order)."""
    P = _projection(vertices, dims) * scale[list(dims)]
    ax.fill(P[:, 0], P[:, 1], facecolor=color, alpha=0.22, edgecolor=color, lw=1.0, label=f"{name} (projection)",
            gid=f"set_{dims[0]}{dims[1]}")


def _set_figure(title: str, sym: str, vertices: np.ndarray, name: str, color: str,
                clouds: Mapping[str, np.ndarray], outside: np.ndarray, prefix: str, lines: bool = False) -> Figure:
    """Two panels, (position, velocity) and (velocity, angle): the set's projection, each axis's points
    (``clouds``, drawn as lines too with ``lines``) and the points outside the set crossed in red (the
    replay's test in 3-D: a point outside can project inside the shadow). The legend sits below the panels."""
    fig = _new_figure((10.0, 4.8))
    scales = state_scales(vertices)
    scale = np.array([f for f, _ in scales])
    for i, dims in enumerate(PROJECTIONS):
        ax = fig.add_subplot(1, 2, i + 1)
        _projected_set(ax, vertices, dims, scale, name, color)
        for n, (axis, pts) in enumerate(clouds.items()):
            st = _style(axis, n)
            q = pts[:, list(dims)] * scale[list(dims)]
            if lines:
                ax.plot(q[:, 0], q[:, 1], color=st["color"], lw=0.5, alpha=0.5, gid=f"{sym}_line_{axis}_{dims[0]}{dims[1]}")
            ax.scatter(q[:, 0], q[:, 1], s=6, label=f"{prefix}, axis {axis} ({len(pts)})", gid=f"{sym}_{axis}_{dims[0]}{dims[1]}",
                       **st)
        if len(outside):
            q = outside[:, list(dims)] * scale[list(dims)]
            ax.scatter(q[:, 0], q[:, 1], s=60, marker="x", color="red", linewidths=1.5,
                       label=f"outside {name} ({len(outside)})", gid=f"outside_{name}_{dims[0]}{dims[1]}")
        ax.set_xlabel(f"{STATE_NAMES[dims[0]]} [{scales[dims[0]][1]}]")
        ax.set_ylabel(f"{STATE_NAMES[dims[1]]} [{scales[dims[1]][1]}]")
        _plain_ticks(ax)
        ax.grid(alpha=0.3)
    handles, labels = fig.axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 4), fontsize=8, frameon=False)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return fig


def fig_disturbance(W: Polytope, traces: Mapping[str, AxisTrace], tol: float = TOLERANCE) -> Figure:
    """Fig. 1: W projected on (position, velocity) and (velocity, angle), with each axis's realisations
    W_k^m (``W_meas``); realisations farther than ``tol`` (∞-norm, the replay's 3-D test) from W are
    crossed in red. Coordinates in milli-units where W is small (:func:`state_scales`)."""
    V = W.vertex_enumeration()
    clouds = {axis: np.asarray(tr.W_meas, dtype=float).reshape(-1, 3) for axis, tr in traces.items()}
    both = np.vstack(list(clouds.values())) if clouds else np.zeros((0, 3))
    outside = both[polytope_distance(W, both) > tol] if len(both) else both
    return _set_figure("Fig. 1: disturbance set W and the flight's realisations W_k^m (projections)", "W_meas", V, "W",
                       "tab:gray", clouds, outside, "W_k^m")


def fig_tube(Z: Polytope, traces: Mapping[str, AxisTrace], tube: MRPI | None = None, tol: float = TOLERANCE) -> Figure:
    """Fig. 2: Z (outer polytope, vertices by half-space intersection) projected on (position, velocity) and
    (velocity, angle), with the error X_k − X̄_k of each axis (controlled samples only). With ``tube`` (the
    exact set, :meth:`TubeDesign.tube`), errors farther than ``tol`` from it (exact ∞-norm distance, the
    replay's test) are crossed in red."""
    try:
        V = Z.vertex_enumeration()
    except TbmpcError as err:
        raise FigureError(f"Fig. 2: cannot enumerate the vertices of Z ({err})") from err
    clouds = {}
    for axis, tr in traces.items():
        e = tr.tube_error
        clouds[axis] = e[np.all(np.isfinite(e), axis=1)]
    errs = np.vstack(list(clouds.values())) if clouds else np.zeros((0, 3))
    outside = errs[np.atleast_1d(tube.distance(errs)) > tol] if tube is not None and len(errs) else np.zeros((0, 3))
    return _set_figure("Fig. 2: tube Z and the error trajectory X − X̄ (projections)", "error", V, "Z", "tab:green",
                       clouds, outside, "X − X̄", lines=True)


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
    fig = _new_figure((8.2, 6.0))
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
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, borderaxespad=0.0)
    ax.set_title("Fig. 3: horizontal trajectory and waypoints")
    fig.tight_layout()
    return fig


def _hlines(ax, t: np.ndarray, lo: float, hi: float, ls: str, color: str, label: str, gid: str) -> None:
    span = [float(t[0]), float(t[-1])] if len(t) else [0.0, 1.0]
    ax.plot(span, [hi, hi], ls=ls, color=color, lw=1.0, label=label, gid=f"{gid}_hi")
    ax.plot(span, [lo, lo], ls=ls, color=color, lw=1.0, gid=f"{gid}_lo")


def fig_time(trace: AxisTrace, art: TubeDesign, axis: str = "x") -> Figure:
    """Fig. 4 for one axis: 4 stacked panels over t — position (with the reference), speed, angle,
    input; real X, U (solid) and nominal X̄, Ū (NaN where the controller was not running), the real
    constraints X, U and the tightened X̄, Ū (dashed)."""
    fig = _new_figure((9.0, 8.4))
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
    for ax in (axs[0], axs[3]):  # beside the panels, never over a constraint line
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)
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
