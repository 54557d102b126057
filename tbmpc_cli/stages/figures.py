"""Figures on disk: each written atomically (temporary name in the folder, then rename), PNG or SVG.

The domain draws (:mod:`tbmpc_cli.replay.figures`, :mod:`tbmpc_cli.ident.heatmap`); the stages
that show figures (replay, report, sweep) write them here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

from matplotlib.figure import Figure

from tbmpc_cli.core.artifacts import atomic_path
from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.ident.heatmap import HeatmapInfo, draw_sweep
from tbmpc_cli.ident.sweep import SweepResult
from tbmpc_cli.replay.data import AxisTrace
from tbmpc_cli.replay.figures import FORMATS, FigureError, figure_makers


def save_figure(fig: Figure, path: str | Path, fmt: str = "png") -> Path:
    """Write ``fig`` atomically as PNG or SVG."""
    if fmt not in FORMATS:
        raise FigureError(f"figure format '{fmt}' is not supported (use one of {', '.join(FORMATS)})")
    p = Path(path)
    with atomic_path(p) as tmp:
        fig.savefig(tmp, format=fmt)
    return p


def draw_figures(
    traces: Mapping[str, AxisTrace], art: TubeDesign, folder: str | Path, fmt: str = "png"
) -> dict[str, Path]:
    """Figs. 1–4 (:func:`tbmpc_cli.replay.figures.figure_makers`) into ``folder`` as ``STEM.png`` (or
    ``.svg``), each written atomically. Returns stem -> path."""
    if fmt not in FORMATS:
        raise FigureError(f"figure format '{fmt}' is not supported (use one of {', '.join(FORMATS)})")
    makers = figure_makers(traces, art)
    out = Path(folder)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise FigureError(f"{out}: cannot create the figures folder ({err.strerror})") from err
    written: dict[str, Path] = {}
    for stem, make in makers.items():
        fig = make()
        try:
            written[stem] = save_figure(fig, out / f"{stem}.{fmt}", fmt)
        except OSError as err:
            raise FigureError(f"{out / f'{stem}.{fmt}'}: cannot write the figure ({err.strerror})") from err
        finally:
            fig.clear()
    return written


def plot_sweep(result: SweepResult, path: str | Path) -> HeatmapInfo:
    """The sweep's heat-map (:func:`tbmpc_cli.ident.heatmap.draw_sweep`) written atomically as PNG."""
    import matplotlib.pyplot as plt

    fig, info = draw_sweep(result)
    try:
        save_figure(fig, path)
    finally:
        plt.close(fig)
    return info
