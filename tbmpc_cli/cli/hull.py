"""`tbmpc hull`: the disturbance set W = conv of a model's residuals."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import numpy as np
import typer

from tbmpc_cli.ident.options import parse_margin
from tbmpc_cli.cli.app import JSON_OPTION, app, command, out
from tbmpc_cli.config import load_config
from tbmpc_cli.ident.stage import run_hull


@app.command("hull")
@command
def hull_cmd(
    inputs: List[Path] = typer.Argument(..., help="Dataset .npz file(s) (logs too when --config is given)."),
    model: Path = typer.Option(..., "--model", help="model.json (from tbmpc identify or sweep-alpha-beta)."),
    out_path: Path = typer.Option(Path("disturbance.json"), "--out", help="Where to write disturbance.json."),
    config: Optional[Path] = typer.Option(None, "--config", help="Pipeline config: axes, identification.trim_quantile/inflate."),
    axis: Optional[str] = typer.Option(None, "--axis", help="Use one axis only (x or y); default: all."),
    trim_quantile: Optional[float] = typer.Option(
        None, "--trim-quantile", help="Drop this fraction of most extreme residuals before the hull (off by default; W then misses them)."
    ),
    inflate: Optional[str] = typer.Option(None, "--inflate", help="Margin added to W: m, or m_pos,m_vel,m_tilt (off by default)."),
    json_out: bool = JSON_OPTION,
) -> None:
    """W = conv{W_k} of the residuals W_k = X_{k+1} − A X_k − B U_k (paper eq. (11)).

    A flat residual cloud is hulled in its affine subspace and reported; such a W has no
    interior and `tbmpc sets` refuses it — add a margin with --inflate.

    Example: tbmpc hull build/dataset.npz --model build/model.json --out build/disturbance.json
    """
    cfg = load_config(config) if config is not None else None
    if cfg is None and inflate is None and trim_quantile is None:
        out.warn("no --config: W is the bare hull (the config's identification.inflate and trim_quantile, which "
                 "the sweep applies, are not); pass --config for the sweep's W")
    d = run_hull(inputs, model, out_path, cfg=cfg, axis=axis, trim_quantile=trim_quantile, inflate=parse_margin(inflate), warn=out.warn)
    np.set_printoptions(precision=4)
    lines = [
        f"wrote {out_path}",
        f"W = conv of {d.n_used} residuals ({d.n_points} recorded): {d.n_vertices} vertices, {d.n_facets} facets",
        "bounding box: " + "  ".join(f"{n} [{lo:.3e}, {hi:.3e}]" for n, lo, hi in zip(("position", "velocity", "tilt"), d.lo, d.hi)),
        *[f"note: {n}" for n in d.notes],
    ]
    out.result({"out": str(out_path), **d.summary()}, "\n".join(lines))
