"""The sweep's heat-map: z_position_width over the (α, β) grid (matplotlib, Agg backend).

Infeasible cells (condition (8) fails) are hatched with a red ×, cells
without an mRPI set (A_K not Schur, W without interior, ...) are grey, and the
chosen cell is circled.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tbmpc_cli.artifacts import atomic_path
from tbmpc_cli.ident.sweep import SweepResult


def plot_sweep(result: SweepResult, path: str | Path) -> None:
    """Write the heat-map PNG atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    width = result.width_grid()
    feas = result.feasible_grid()
    a, b = np.asarray(result.alphas), np.asarray(result.betas)
    fig, ax = plt.subplots(figsize=(6.4, 5.2), dpi=110)
    try:
        cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.8")
        im = ax.imshow(np.ma.masked_invalid(width), origin="lower", cmap=cmap, aspect="auto")
        fig.colorbar(im, ax=ax, label="position width of Z: h_Z(e1) + h_Z(-e1) [m]")
        bad_i, bad_j = np.nonzero(~feas)
        ax.scatter(bad_j, bad_i, marker="x", color="red", s=30, linewidths=1.2, label="condition (8) fails")
        best = result.best
        if best is not None:
            i, j = result.alphas.index(best.alpha), result.betas.index(best.beta)
            ax.scatter([j], [i], s=260, facecolors="none", edgecolors="magenta", linewidths=2.2, label=f"chosen α={best.alpha:.4g}, β={best.beta:.4g}")
        step_a = max(1, len(a) // 10)
        step_b = max(1, len(b) // 10)
        ax.set_yticks(range(0, len(a), step_a), [f"{v:.3g}" for v in a[::step_a]])
        ax.set_xticks(range(0, len(b), step_b), [f"{v:.3g}" for v in b[::step_b]], rotation=45)
        ax.set_ylabel("α (bound on a_v)")
        ax.set_xlabel("β (bound on a_φ)")
        ax.set_title("α/β sweep: mRPI outer approximation, projection on position")
        fig.legend(loc="lower center", ncol=2, fontsize=8, frameon=False)
        fig.tight_layout(rect=(0, 0.06, 1, 1))
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
