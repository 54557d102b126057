"""The sweep heat-map: the colour scale spans the feasible cells only, infeasible cells are grey;
with no feasible cell, the cells are coloured by their violation of condition (8) and the closest is circled.

Checked on the pixels of the written PNG (matplotlib.image.imread), at each cell's centre as
reported by plot_sweep, and through `tbmpc sweep-alpha-beta --plot` on the sample logs.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib
import matplotlib.image
import numpy as np
import pytest
from typer.testing import CliRunner

from tbmpc_cli.cli import app
from tbmpc_cli.ident.heatmap import CLOSEST_COLOUR, INFEASIBLE_GREY, NO_SET_GREY, VIOLATION_CMAP, colour_scale
from tbmpc_cli.stages.figures import plot_sweep
from tbmpc_cli.ident.sweep import HullOptions, SweepCell, SweepResult

VIRIDIS = matplotlib.colormaps["viridis"]


def _result(widths: np.ndarray, feasible: np.ndarray, alphas=None, betas=None) -> SweepResult:
    alphas = alphas or [0.90 + 0.01 * i for i in range(widths.shape[0])]
    betas = betas or [0.90 + 0.01 * j for j in range(widths.shape[1])]
    cells = []
    for i, a in enumerate(alphas):
        for j, b in enumerate(betas):
            w = None if not np.isfinite(widths[i, j]) else float(widths[i, j])
            cells.append(SweepCell(alpha=a, beta=b, A=np.eye(3), B=np.zeros((3, 1)), z_position_width=w,
                                   feasible=bool(feasible[i, j]) and w is not None, slack=None if w is None else 0.1))
    return SweepResult(alphas, betas, cells, ["x"], 100, HullOptions(), 1e-4)


def _pixel(img: np.ndarray, centre: np.ndarray, dy: float) -> np.ndarray:
    """The median colour of a 5×5 patch at ``dy`` pixels above the cell centre (clear of the text)."""
    r, c = int(round(centre[0] - dy)), int(round(centre[1]))
    return np.median(img[r - 2:r + 3, c - 2:c + 3, :3].reshape(-1, 3), axis=0)


def test_colour_scale_spans_the_feasible_widths_only() -> None:
    w = np.array([[1.2, 140.0], [1.1, np.nan]])
    f = np.array([[True, False], [True, False]])
    s = colour_scale(w, f)
    assert (s.vmin, s.vmax, s.log) == (1.1, 1.2, False)
    s = colour_scale(np.array([[1.0, 50.0]]), np.array([[True, True]]))
    assert (s.vmin, s.vmax, s.log) == (1.0, 50.0, True)
    s = colour_scale(np.array([[2.0, 140.0]]), np.array([[True, False]]))
    assert s.vmin < 2.0 < s.vmax and s.vmax - s.vmin == pytest.approx(0.2) and not s.log
    assert colour_scale(np.array([[3.0]]), np.array([[False]])) is None


def test_png_colours_the_feasible_cells_across_the_scale_and_greys_the_rest(tmp_path: Path) -> None:
    # a real design's shape: feasible widths near 1.1 m, infeasible cells up to ~140 m, one cell without Z
    w = np.array([[140.0, 80.0, 1.10, 1.20], [90.0, 1.15, 1.12, 1.18], [np.nan, 30.0, 2.0, 1.16]])
    f = np.array([[False, False, True, True], [False, True, True, True], [False, False, False, True]])
    png = tmp_path / "h.png"
    info = plot_sweep(_result(w, f), png)
    assert (info.feasible, info.infeasible, info.no_set) == (6, 5, 1)
    assert (info.scale.vmin, info.scale.vmax, info.scale.log) == (1.10, 1.20, False)
    img = matplotlib.image.imread(png)
    dy = 0.3 * abs(info.centres[1, 0, 0] - info.centres[0, 0, 0])
    for i, j in zip(*np.nonzero(f)):
        expected = np.asarray(VIRIDIS((w[i, j] - 1.10) / 0.10))[:3]
        np.testing.assert_allclose(_pixel(img, info.centres[i, j], dy), expected, atol=0.03)
    # the narrowest and the widest feasible cells sit at the two ends of the scale
    lo, hi = _pixel(img, info.centres[0, 2], dy), _pixel(img, info.centres[0, 3], dy)
    assert np.abs(lo - hi).max() > 0.5
    for i, j in zip(*np.nonzero(~f & np.isfinite(w))):
        np.testing.assert_allclose(_pixel(img, info.centres[i, j], dy), [INFEASIBLE_GREY] * 3, atol=0.02)
    patch = img[int(info.centres[2, 0, 0]) - 8:int(info.centres[2, 0, 0]) + 8,
                int(info.centres[2, 0, 1]) - 8:int(info.centres[2, 0, 1]) + 8, :3]
    grey = patch[np.ptp(patch, axis=2) < 0.02]  # hatch lines and fill are both grey
    assert len(grey) == patch.shape[0] * patch.shape[1]
    assert np.median(grey[:, 0]) == pytest.approx(NO_SET_GREY, abs=0.03)


def test_wide_feasible_range_gets_a_log_scale(tmp_path: Path) -> None:
    w = np.array([[1.0, np.sqrt(40.0), 40.0]])
    info = plot_sweep(_result(w, np.ones_like(w, dtype=bool)), tmp_path / "log.png")
    assert info.scale.log
    img = matplotlib.image.imread(tmp_path / "log.png")
    dy = 0.3 * 100  # one row: the cells are tall
    np.testing.assert_allclose(_pixel(img, info.centres[0, 1], dy), np.asarray(VIRIDIS(0.5))[:3], atol=0.03)


def test_sweep_cli_plot_on_the_sample_logs_colours_only_the_feasible_cells(tmp_path: Path) -> None:
    runner = CliRunner()
    ds = tmp_path / "dataset.npz"
    r = runner.invoke(app, ["ingest", "data/ident-seed1.mcap", "--config", "pipelines/ardrone2.yaml", "--out", str(ds)])
    assert r.exit_code == 0, r.output
    png, sweep = tmp_path / "heatmap.png", tmp_path / "sweep.json"
    r = runner.invoke(app, ["sweep-alpha-beta", str(ds), "--config", "pipelines/ardrone2.yaml", "--out", str(sweep),
                            "--plot", str(png), "--alpha-grid", "0.88,0.98,6", "--beta-grid", "0.86,0.96,6"])
    assert r.exit_code == 0, r.output
    doc = json.loads(sweep.read_text())
    cells = doc["cells"]
    feas = [c["z_position_width"] for c in cells if c["feasible"]]
    infeas = [c["z_position_width"] for c in cells if not c["feasible"] and c["z_position_width"] is not None]
    assert feas and infeas and max(infeas) > max(feas)
    img = matplotlib.image.imread(png)
    res = _result(np.array([c["z_position_width"] if c["z_position_width"] is not None else np.nan
                            for c in cells]).reshape(6, 6), np.array([c["feasible"] for c in cells]).reshape(6, 6),
                  doc["grid"]["alpha"], doc["grid"]["beta"])
    info = plot_sweep(res, tmp_path / "again.png")  # the same layout: the centres of the CLI's image
    assert matplotlib.image.imread(tmp_path / "again.png").shape == img.shape
    dy = 0.3 * abs(info.centres[1, 0, 0] - info.centres[0, 0, 0])
    lo, hi = min(feas), max(feas)
    for k, c in enumerate(cells):
        i, j = divmod(k, 6)
        px = _pixel(img, info.centres[i, j], dy)
        if c["feasible"]:
            np.testing.assert_allclose(px, np.asarray(VIRIDIS((c["z_position_width"] - lo) / (hi - lo)))[:3], atol=0.03)
        elif c["z_position_width"] is not None:
            np.testing.assert_allclose(px, [INFEASIBLE_GREY] * 3, atol=0.02)


def test_no_feasible_cell_colours_the_violations_and_circles_the_closest(tmp_path: Path) -> None:
    w = np.array([[1.3, 1.2, 1.4], [1.25, 1.1, 1.5], [np.nan, 1.6, 1.7]])
    viol = np.array([[0.8, 0.5, 0.9], [0.6, 0.3, 1.1], [np.nan, 1.2, 1.3]])
    res = _result(w, np.zeros_like(w, dtype=bool))
    for c, v in zip(res.cells, viol.ravel()):
        c.violation = None if not np.isfinite(v) else float(v)
    assert res.best is None and (res.closest.alpha, res.closest.beta) == (res.alphas[1], res.betas[1])
    png = tmp_path / "none.png"
    info = plot_sweep(res, png)
    assert info.scale is None and info.closest == (1, 1) and (info.feasible, info.infeasible, info.no_set) == (0, 8, 1)
    assert (info.violation_scale.vmin, info.violation_scale.vmax) == (0.3, 1.3)
    img = matplotlib.image.imread(png)
    dy = 0.3 * abs(info.centres[1, 0, 0] - info.centres[0, 0, 0])
    cmap = matplotlib.colormaps[VIOLATION_CMAP]
    for i, j in zip(*np.nonzero(np.isfinite(viol))):
        expected = np.asarray(cmap((viol[i, j] - 0.3) / 1.0))[:3]
        np.testing.assert_allclose(_pixel(img, info.centres[i, j], dy), expected, atol=0.03)
    ring = np.asarray(matplotlib.colors.to_rgb(CLOSEST_COLOUR))

    def ring_pixels(i: int, j: int) -> int:
        r, c = (int(round(v)) for v in info.centres[i, j])
        patch = img[r - 20:r + 21, c - 20:c + 21, :3]
        return int((np.abs(patch - ring).max(axis=2) < 0.08).sum())

    assert ring_pixels(1, 1) > 30  # the dashed ring around the closest cell
    assert all(ring_pixels(i, j) == 0 for i in range(3) for j in range(3) if (i, j) != (1, 1))
