"""The paper's Figs. 1–4: the plotted series are the replay's data (read back from the artists),
the sets are drawn from their exact hulls, and the files are non-trivial images written atomically."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import matplotlib.image as mpimg
import numpy as np
import pytest
from scipy.spatial import ConvexHull

import report_helpers as rh
from tbmpc_cli.replay.data import FIGURES
from tbmpc_cli.replay.figures import (
    FigureError,
    fig_disturbance,
    fig_time,
    fig_trajectory,
    fig_tube,
    state_scales,
    waypoints,
)
from tbmpc_cli.stages.figures import draw_figures


@pytest.fixture(scope="module")
def flight():
    return rh.flight()


def by_gid(ax, gid):
    found = [a for a in [*ax.lines, *ax.collections, *ax.patches] if a.get_gid() == gid]
    assert len(found) == 1, f"expected one artist '{gid}', found {len(found)}"
    return found[0]


def offsets(coll) -> np.ndarray:
    return np.asarray(coll.get_offsets(), dtype=float)


def polygon(ax, gid) -> np.ndarray:
    (patch,) = [p for p in ax.patches if p.get_gid() == gid]
    xy = np.asarray(patch.get_xy(), dtype=float)
    return xy[:-1] if np.allclose(xy[0], xy[-1]) else xy


def _projection_of(V: np.ndarray, dims) -> np.ndarray:
    P = V[:, list(dims)]
    return P[ConvexHull(P).vertices]


def test_fig1_projects_W_and_each_axis_realisations_in_milli_units(flight):
    art, traces = flight
    fig = fig_disturbance(art.W, traces)
    V = art.W.vertices
    assert np.abs(V).max() < 0.05  # W of residuals: every state in milli-units
    assert state_scales(V) == [(1e3, "mm"), (1e3, "mm/s"), (1e3, "mrad")]
    axes = fig.axes[:2]
    fig.canvas.draw()
    for ax, dims in zip(axes, ((0, 1), (1, 2))):
        tag = f"{dims[0]}{dims[1]}"
        for axis, tr in traces.items():
            np.testing.assert_allclose(offsets(by_gid(ax, f"W_meas_{axis}_{tag}")), 1e3 * tr.W_meas[:, list(dims)],
                                       rtol=1e-12)
        # the projection of W is the hull of its projected vertices, nothing else
        got = polygon(ax, f"set_{tag}")
        want = 1e3 * _projection_of(V, dims)
        assert len(got) == len(want)
        assert np.abs(got[:, None, :] - want[None, :, :]).max(axis=2).min(axis=1).max() < 1e-9
        assert 0.0 < by_gid(ax, f"set_{tag}").get_alpha() < 0.5
        for a in (ax.xaxis, ax.yaxis):  # plain tick labels: no "1e−4" multiplier, no offset
            assert a.get_offset_text().get_text() == ""
            assert all("e" not in t.get_text() for t in a.get_ticklabels())
    assert [a.get_xlabel() for a in axes] == ["position [mm]", "velocity [mm/s]"]
    assert [a.get_ylabel() for a in axes] == ["velocity [mm/s]", "angle [mrad]"]
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("axis x" in t for t in labels) and any("axis y" in t for t in labels) and "W (projection)" in labels
    assert all(ax.get_legend() is None for ax in axes)  # one legend, below the panels


def test_fig2_projects_Z_outer_polytope_and_the_error_trajectory(flight):
    art, traces = flight
    partial = dict(traces)
    ctl = traces["y"].controlled.copy()
    ctl[:15] = False  # the controller started late on y: no error there
    partial["y"] = dataclasses.replace(traces["y"], controlled=ctl)
    fig = fig_tube(art.Z, partial)
    V = art.Z.vertex_enumeration()
    assert state_scales(V) == [(1.0, "m"), (1.0, "m/s"), (1.0, "rad")]  # Z is not small
    for ax, dims in zip(fig.axes[:2], ((0, 1), (1, 2))):
        tag = f"{dims[0]}{dims[1]}"
        for axis, tr in partial.items():
            e = (tr.X - tr.Xbar)[tr.controlled]
            np.testing.assert_array_equal(offsets(by_gid(ax, f"error_{axis}_{tag}")), e[:, list(dims)])
        assert len(offsets(by_gid(ax, f"error_y_{tag}"))) == len(traces["y"].t) - 15
        got = polygon(ax, f"set_{tag}")
        # the shadow of Z spans its support in ±e_j of the two coordinates
        for c, j in enumerate(dims):
            e = np.eye(3)[j]
            assert got[:, c].max() == pytest.approx(art.Z.support(e), abs=1e-9)
            assert got[:, c].min() == pytest.approx(-art.Z.support(-e), abs=1e-9)
    assert fig.axes[0].get_xlabel() == "position [m]" and fig.axes[1].get_ylabel() == "angle [rad]"


def _bbox(artist, fig):
    return artist.get_window_extent(fig.canvas.get_renderer())


def test_legends_of_figs_3_and_4_cover_no_axes(flight):
    """The legends sit beside the panels: their boxes overlap no axes (so no constraint line or data)."""
    art, traces = flight
    for fig in (fig_trajectory(traces, art.X, art.Xbar), fig_time(traces["x"], art, "x")):
        fig.canvas.draw()
        legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
        assert legends
        for leg in legends:
            box = _bbox(leg, fig)
            assert all(box.x0 >= _bbox(ax.patch, fig).x1 - 1e-6 or not box.overlaps(_bbox(ax.patch, fig))
                       for ax in fig.axes)


def test_fig3_trajectory_waypoints_and_flight_zone(flight):
    art, traces = flight
    fig = fig_trajectory(traces, art.X, art.Xbar)
    ax = fig.axes[0]
    line = by_gid(ax, "trajectory")
    np.testing.assert_array_equal(line.get_xdata(), traces["x"].X[:, 0])
    np.testing.assert_array_equal(line.get_ydata(), traces["y"].X[:, 0])
    wp = by_gid(ax, "waypoints")
    got = np.c_[wp.get_xdata(), wp.get_ydata()]
    want = np.array(list(zip(rh.WAYPOINTS["x"], rh.WAYPOINTS["y"])))  # one switch of both axes per SWITCH steps
    np.testing.assert_allclose(got, want)
    zone = by_gid(ax, "X")
    assert (zone.get_x(), zone.get_y()) == pytest.approx((-0.6, -0.6))
    assert (zone.get_width(), zone.get_height()) == pytest.approx((2.4, 2.4))
    tight = by_gid(ax, "X̄")
    assert tight.get_x() == pytest.approx(-art.Xbar.h[3]) and tight.get_width() == pytest.approx(art.Xbar.h[0] + art.Xbar.h[3])
    assert ax.get_xlabel() == "x position [m]" and ax.get_ylabel() == "y position [m]"
    with pytest.raises(FigureError, match="both axes"):
        fig_trajectory({"x": traces["x"]})


def test_waypoints_are_the_reference_changes():
    rx = np.array([np.nan, 0.0, 0.0, 0.5, 0.5, 0.5, 0.5, 1.0])
    ry = np.array([np.nan, 0.0, 0.0, 0.0, 0.2, 0.2, 0.2, 0.2])
    np.testing.assert_array_equal(waypoints(rx, ry), [[0.0, 0.0], [0.5, 0.0], [0.5, 0.2], [1.0, 0.2]])
    assert waypoints(np.full(3, np.nan), np.zeros(3)).shape == (0, 2)


def test_fig4_series_and_constraints_equal_the_data(flight):
    art, traces = flight
    tr = traces["x"]
    ctl = tr.controlled.copy()
    ctl[-20:] = False  # controller stopped: nominal and reference not drawn there
    tr = dataclasses.replace(tr, controlled=ctl)
    fig = fig_time(tr, art, "x")
    axs = fig.axes
    assert len(axs) == 4
    X_lo, X_hi = -art.X.h[3:], art.X.h[:3]
    Xb_lo, Xb_hi = art.x_lo, art.x_hi
    nominal = np.where(ctl[:, None], tr.Xbar, np.nan)
    for j in range(3):
        ax = axs[j]
        np.testing.assert_array_equal(by_gid(ax, f"X{j}").get_xdata(), tr.t)
        np.testing.assert_array_equal(by_gid(ax, f"X{j}").get_ydata(), tr.X[:, j])
        np.testing.assert_array_equal(by_gid(ax, f"Xbar{j}").get_ydata(), nominal[:, j])
        assert by_gid(ax, f"X{j}_bound_hi").get_ydata() == pytest.approx([X_hi[j]] * 2)
        assert by_gid(ax, f"X{j}_bound_lo").get_ydata() == pytest.approx([X_lo[j]] * 2)
        hi = by_gid(ax, f"Xbar{j}_bound_hi")
        assert hi.get_ydata() == pytest.approx([Xb_hi[j]] * 2) and hi.get_linestyle() == "--"
        assert by_gid(ax, f"Xbar{j}_bound_lo").get_ydata() == pytest.approx([Xb_lo[j]] * 2)
        assert by_gid(ax, f"X{j}_bound_hi").get_xdata() == pytest.approx([tr.t[0], tr.t[-1]])
    np.testing.assert_array_equal(by_gid(axs[0], "reference").get_ydata(), np.where(ctl, tr.reference, np.nan))
    np.testing.assert_array_equal(by_gid(axs[3], "U").get_ydata(), tr.U)
    np.testing.assert_array_equal(by_gid(axs[3], "Ubar").get_ydata(), np.where(ctl, tr.Ubar, np.nan))
    assert by_gid(axs[3], "U_bound_hi").get_ydata() == pytest.approx([0.56, 0.56])
    assert by_gid(axs[3], "Ubar_bound_lo").get_ydata() == pytest.approx([art.u_lo] * 2)
    assert [a.get_ylabel() for a in axs] == ["position [m]", "speed [m/s]", "angle [rad]", "input [-]"]
    assert axs[3].get_xlabel() == "t [s]"
    # the flight respects the tightened input in nominal and the real one in reality
    assert np.all(np.abs(tr.U) <= 0.56) and np.all(np.abs(tr.Ubar) <= art.u_hi + 1e-6)


def _non_trivial(path) -> None:
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] >= 400 and img.shape[1] >= 400
    rgb = img[..., :3]
    assert rgb.std() > 0.05
    ink = np.mean(np.any(rgb < 0.85, axis=2))  # share of pixels that are not (near-)white background
    assert 0.02 < ink < 0.9
    assert len(np.unique((rgb * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 50


def test_draw_figures_writes_five_non_trivial_pngs_atomically(flight, tmp_path):
    art, traces = flight
    paths = draw_figures(traces, art, tmp_path / "figs")
    assert set(paths) == set(FIGURES)
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == sorted(f"{s}.png" for s in FIGURES)  # no temp left
    for p in paths.values():
        assert p.stat().st_size > 20_000
        _non_trivial(p)
    # the figures differ from one another
    sizes = {p.stat().st_size for p in paths.values()}
    assert len(sizes) == len(paths)


def test_draw_figures_svg_one_axis_and_refusals(flight, tmp_path):
    art, traces = flight
    paths = draw_figures({"y": traces["y"]}, art, tmp_path, fmt="svg")
    assert set(paths) == {"fig1_disturbance", "fig2_tube", "fig4_y"}  # no Fig. 3 without both axes
    for p in paths.values():
        root = ET.parse(p).getroot()
        assert root.tag.endswith("svg")
        assert ("position [mm]" if p.stem == "fig1_disturbance" else "position [m]") in p.read_text()
    good = (tmp_path / "fig4_y.svg").read_bytes()
    with pytest.raises(FigureError, match="format 'jpg'"):
        draw_figures(traces, art, tmp_path, fmt="jpg")
    with pytest.raises(FigureError, match="no axis"):
        draw_figures({}, art, tmp_path)
    assert (tmp_path / "fig4_y.svg").read_bytes() == good
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())


def test_figures_are_headless_and_leave_no_pyplot_state(flight):
    import matplotlib.pyplot as plt

    art, traces = flight
    before = plt.get_fignums()
    fig_time(traces["x"], art)
    assert plt.get_fignums() == before


def test_figures_cross_the_realisations_outside_W_and_the_errors_outside_Z(flight):
    art, traces = flight
    kicks = (100, 150)
    kicked = {"x": rh.closed_loop(art, "x", seed=11, kick={k: np.array([0.0, 0.7, 0.0]) for k in kicks}), "y": traces["y"]}
    fig = fig_disturbance(art.W, kicked)
    scale = np.array([f for f, _ in state_scales(art.W.vertices)])
    for ax, dims in zip(fig.axes[:2], ((0, 1), (1, 2))):  # the replay's 3-D test, drawn in both projections
        crossed = offsets(by_gid(ax, f"outside_W_{dims[0]}{dims[1]}"))
        np.testing.assert_allclose(crossed, (kicked["x"].W_meas[list(kicks)] * scale)[:, list(dims)], rtol=1e-12)
    Z = art.mrpi
    fig = fig_tube(art.Z, kicked, Z)
    e = kicked["x"].tube_error
    outside = ~Z.contains(e, tol=1e-7)
    assert outside.sum() >= 2 and not outside[: kicks[0] + 1].any()  # the error leaves Z after the first kick
    for ax, dims in zip(fig.axes[:2], ((0, 1), (1, 2))):
        np.testing.assert_array_equal(offsets(by_gid(ax, f"outside_Z_{dims[0]}{dims[1]}")), e[outside][:, list(dims)])
    # a flight inside W and Z has no crosses
    for fig in (fig_disturbance(art.W, traces), fig_tube(art.Z, traces, Z)):
        assert not [c for ax in fig.axes for c in ax.collections if str(c.get_gid()).startswith("outside_")]


def test_fig3_labels_revisited_waypoints_once_with_their_order(flight):
    art, traces = flight
    tx, ty = traces["x"], traces["y"]
    n = len(tx.t)
    # waypoints (0,0) -> (0.3,0) -> (0,0) -> (0.3,0.3): the first place is visited twice
    seq = np.array([[0.0, 0.0], [0.3, 0.0], [0.0, 0.0], [0.3, 0.3]])
    ref = seq[np.minimum(np.arange(n) * 4 // n, 3)]
    fig = fig_trajectory({"x": dataclasses.replace(tx, reference=ref[:, 0]), "y": dataclasses.replace(ty, reference=ref[:, 1])})
    ax = fig.axes[0]
    wp = by_gid(ax, "waypoints")
    np.testing.assert_array_equal(np.c_[wp.get_xdata(), wp.get_ydata()], seq)
    labels = {(t.xy[0], t.xy[1]): t.get_text() for t in ax.texts}
    assert labels == {(0.0, 0.0): "1, 3", (0.3, 0.0): "2", (0.3, 0.3): "4"}


def test_hull_triangles_of_a_cube_and_of_a_flat_cloud():
    from tbmpc_cli.replay.figures import hull_triangles
    from tbmpc_cli.core.polytope import Polytope

    cube = Polytope.from_box([-1, -2, -3], [1, 2, 3]).vertices
    tri = hull_triangles(cube)
    assert tri.shape == (12, 3, 3)  # 6 faces, 2 triangles each
    # total area equals the box's surface 2(ab + bc + ca) with edges 2, 4, 6
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    assert area == pytest.approx(2 * (2 * 4 + 4 * 6 + 6 * 2))
    flat = np.c_[np.random.default_rng(0).uniform(size=(20, 2)), np.zeros(20)]
    assert hull_triangles(flat) is None and hull_triangles(cube[:3]) is None
