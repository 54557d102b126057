"""The sweep's heat-map: z_position_width over the (α, β) grid (matplotlib, Agg backend).

Colour scale (:func:`colour_scale`): only the **feasible** cells (condition (8)
holds) are coloured, and the scale spans their widths alone, so the cells the
rule chooses between are told apart even when an infeasible cell's Z is a
hundred times wider. When the feasible widths span more than a factor
:data:`LOG_RATIO` the scale is logarithmic. Infeasible cells (Z computed,
condition (8) fails) are light grey with a red ×, cells without an mRPI set
(A_K not Schur, W without interior, ...) dark grey and hatched; neither is
coloured. Feasible cells carry their width in metres when the grid is small
enough to read it (at most :data:`ANNOTATE_MAX` cells per side). The chosen
cell is circled. With no feasible cell the infeasible cells are coloured
instead by their violation of condition (8) (:func:`tbmpc_cli.ident.sweep.violation`,
the excess summed relative to the constraints' ranges; colour map
:data:`VIOLATION_CMAP`, linear from the smallest to the largest), so the
figure shows where the grid comes closest; the closest cell
(:attr:`tbmpc_cli.ident.sweep.SweepResult.closest`) is circled in
:data:`CLOSEST_COLOUR`, dashed, and the title says that no cell is feasible.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from tbmpc_cli.ident.sweep import SweepResult

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: feasible widths spanning more than this factor get a logarithmic colour scale
LOG_RATIO = 10.0
#: widths are written into the cells of grids up to this many cells per side
ANNOTATE_MAX = 12
INFEASIBLE_GREY = 0.82
NO_SET_GREY = 0.45
#: the ring around the chosen cell, and around the closest cell when none is feasible
CHOSEN_COLOUR = "magenta"
CLOSEST_COLOUR = "darkorange"
#: the colour map of the violations when no cell is feasible (light: closest)
VIOLATION_CMAP = "YlOrRd"


@dataclass(frozen=True)
class ColourScale:
    """The colour scale of the heat-map: ``vmin``..``vmax`` over the feasible widths, ``log`` or linear."""

    vmin: float
    vmax: float
    log: bool


@dataclass
class HeatmapInfo:
    """What :func:`draw_sweep` drew: the scale, the cell counts, and each cell's centre in image
    pixels (row from the top, column from the left; (len(alphas), len(betas), 2)) for checks."""

    scale: ColourScale | None
    feasible: int
    infeasible: int
    no_set: int
    centres: np.ndarray = field(repr=False)
    #: (row, column) of the closest cell, circled when no cell is feasible (else None)
    closest: tuple[int, int] | None = None
    #: the colour range of the violations, drawn when no cell is feasible (else None)
    violation_scale: ColourScale | None = None


def colour_scale(width: np.ndarray, feasible: np.ndarray) -> ColourScale | None:
    """The colour range of the feasible, finite widths (None when there is none).

    A single feasible width (or all equal) gets a ±5 % range so that the colour bar has a length;
    a range wider than :data:`LOG_RATIO` (with a positive lower end) is logarithmic."""
    w = np.asarray(width, dtype=float)[np.asarray(feasible, dtype=bool) & np.isfinite(width)]
    if w.size == 0:
        return None
    lo, hi = float(w.min()), float(w.max())
    if hi <= lo:
        pad = 0.05 * abs(lo) if lo != 0 else 1e-3
        return ColourScale(lo - pad, hi + pad, False)
    return ColourScale(lo, hi, lo > 0 and hi / lo > LOG_RATIO)


def draw_sweep(result: SweepResult) -> tuple["Figure", HeatmapInfo]:
    """The heat-map (module docstring) and what was drawn; the caller saves the figure (at its dpi,
    so that ``centres`` are the cells' pixels) and closes it (``matplotlib.pyplot.close``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap, LogNorm, Normalize
    from matplotlib.patches import Patch

    width = result.width_grid()
    feas = result.feasible_grid() & np.isfinite(width)
    no_set = ~np.isfinite(width)
    infeas = ~feas & ~no_set
    a, b = np.asarray(result.alphas), np.asarray(result.betas)
    scale = colour_scale(width, feas)
    fig, ax = plt.subplots(figsize=(6.4, 5.4), dpi=110)
    try:  # closed here only when drawing fails
        # the greys first (an image of category codes), the feasible widths on top
        grey = np.where(no_set, 0.0, 1.0)
        ax.imshow(grey, origin="lower", aspect="auto", vmin=0.0, vmax=1.0,
                  cmap=ListedColormap([str(NO_SET_GREY), str(INFEASIBLE_GREY)]))
        if scale is not None:
            norm = (LogNorm if scale.log else Normalize)(vmin=scale.vmin, vmax=scale.vmax)
            im = ax.imshow(np.ma.masked_where(~feas, width), origin="lower", aspect="auto",
                           cmap=matplotlib.colormaps["viridis"], norm=norm)
            label = "position width of Z: h_Z(e1) + h_Z(-e1) [m], feasible cells"
            fig.colorbar(im, ax=ax, label=label + (" (log scale)" if scale.log else ""))
        vscale = None
        viol = np.array([np.nan if c.violation is None else c.violation for c in result.cells],
                        dtype=float).reshape(width.shape)
        if scale is None and (infeas & np.isfinite(viol)).any():
            vscale = colour_scale(viol, infeas & np.isfinite(viol))
            assert vscale is not None
            vscale = ColourScale(vscale.vmin, vscale.vmax, False)
            vim = ax.imshow(np.ma.masked_where(~(infeas & np.isfinite(viol)), viol), origin="lower", aspect="auto",
                            cmap=matplotlib.colormaps[VIOLATION_CMAP], norm=Normalize(vmin=vscale.vmin, vmax=vscale.vmax))
            fig.colorbar(vim, ax=ax, label="violation of condition (8): Σ excess / constraint range")
        ni, nj = width.shape
        for i, j in zip(*np.nonzero(no_set)):
            ax.add_patch(matplotlib.patches.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="///",
                                                      edgecolor="0.2", linewidth=0))
        bad_i, bad_j = np.nonzero(infeas)
        ax.scatter(bad_j, bad_i, marker="x", color="red", s=30, linewidths=1.2)
        if scale is not None and max(ni, nj) <= ANNOTATE_MAX:
            cut = np.sqrt(scale.vmin * scale.vmax) if scale.log else 0.5 * (scale.vmin + scale.vmax)
            for i, j in zip(*np.nonzero(feas)):
                ax.text(j, i, f"{width[i, j]:.4g}", ha="center", va="center", fontsize=7,
                        color="black" if width[i, j] > cut else "white")
        handles = [Patch(facecolor=str(INFEASIBLE_GREY), edgecolor="red", label=f"condition (8) fails ({int(infeas.sum())})")]
        if no_set.any():
            handles.append(Patch(facecolor=str(NO_SET_GREY), hatch="///", label=f"no mRPI set ({int(no_set.sum())})"))
        best = result.best
        if best is not None:
            i, j = result.alphas.index(best.alpha), result.betas.index(best.beta)
            handles.append(ax.scatter([j], [i], s=260, facecolors="none", edgecolors=CHOSEN_COLOUR, linewidths=2.2,
                                      label=f"chosen α={best.alpha:.4g}, β={best.beta:.4g}"))
        near = result.closest
        closest = None
        if near is not None:
            closest = (result.alphas.index(near.alpha), result.betas.index(near.beta))
            handles.append(ax.scatter([closest[1]], [closest[0]], s=260, facecolors="none", edgecolors=CLOSEST_COLOUR,
                                      linewidths=2.2, linestyles="--",
                                      label=f"closest α={near.alpha:.4g}, β={near.beta:.4g} (not feasible)"))
        step_a = max(1, len(a) // 10)
        step_b = max(1, len(b) // 10)
        ax.set_yticks(range(0, len(a), step_a), [f"{v:.3g}" for v in a[::step_a]])
        ax.set_xticks(range(0, len(b), step_b), [f"{v:.3g}" for v in b[::step_b]], rotation=45)
        ax.set_xlim(-0.5, nj - 0.5)
        ax.set_ylim(-0.5, ni - 0.5)
        ax.set_ylabel("α (bound on a_v)")
        ax.set_xlabel("β (bound on a_φ)")
        n_feas = int(feas.sum())
        if n_feas:
            ax.set_title(f"α/β sweep: width of Z on position ({n_feas} of {feas.size} cells feasible)")
        else:
            ax.set_title(f"α/β sweep: no cell of {feas.size} satisfies condition (8)")
        fig.legend(handles=handles, loc="lower center", ncol=2, fontsize=8, frameon=False)
        fig.tight_layout(rect=(0, 0.08, 1, 1))
        fig.canvas.draw()
        jj, ii = np.meshgrid(np.arange(nj), np.arange(ni))
        px = ax.transData.transform(np.column_stack([jj.ravel(), ii.ravel()]).astype(float))
        height = fig.canvas.get_width_height()[1]
        centres = np.stack([height - px[:, 1], px[:, 0]], axis=1).reshape(ni, nj, 2)
    except BaseException:
        plt.close(fig)
        raise
    return fig, HeatmapInfo(scale=scale, feasible=n_feas, infeasible=int(infeas.sum()), no_set=int(no_set.sum()),
                       centres=centres, closest=closest, violation_scale=vscale)
