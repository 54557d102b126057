"""`tbmpc sweep-alpha-beta`: choose (α, β) of (12) by the smallest position width of Z."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import List, Optional

import typer

from tbmpc_cli.cli.options import parse_grid, parse_margin
from tbmpc_cli.core.artifacts import guard_outputs, out_file
from tbmpc_cli.cli.app import JSON_OPTION, app, command, out
from tbmpc_cli.cli.identify import describe
from tbmpc_cli.core.config import load_config
from tbmpc_cli.stages.progress import progress_bar
from tbmpc_cli.stages.sweep import SweepFailed, SweepRun, run_sweep


def _human(run: SweepRun, out_path: Path, plot: Optional[Path]) -> str:
    s = run.sweep
    best = s.best
    assert best is not None and best.z_support is not None and best.kz_support is not None
    hz = best.z_support
    lines = [
        f"wrote {out_path} ({len(s.cells)} cells, {sum(c.feasible for c in s.cells)} feasible) and {run.model_path}"
        + (f" and {plot}" if plot else ""),
        f"chosen α = {best.alpha:.4g}, β = {best.beta:.4g}: position width of Z {best.z_position_width:.4f} m "
        f"(mRPI s = {best.mrpi_s}, tightest condition-(8) slack {best.slack:.4f})",
        "  h_Z(+e): " + "  ".join(f"{v:.4f}" for v in hz[:3]) + "   h_Z(-e): " + "  ".join(f"{v:.4f}" for v in hz[3:])
        + f"   h_KZ: {max(best.kz_support):.4f}",
        *describe(run.chosen),
    ]
    return "\n".join(lines)


@app.command("sweep-alpha-beta")
@command
def sweep_cmd(
    inputs: List[Path] = typer.Argument(..., metavar="INPUT", help="Flight logs (ingested on the fly) and/or dataset .npz files."),
    config: Path = typer.Option(..., "--config", "-c",
                                help="Pipeline config (identification.sweep grid, K, constraints, sets.epsilon)."),
    out_path: Path = typer.Option(Path("sweep.json"), "--out", "-o", help="Where to write sweep.json."),
    model_out: Optional[Path] = typer.Option(None, "--model-out", help="The chosen model.json (default: beside --out)."),
    jobs: int = typer.Option(1, "--jobs", "-j", help="Worker processes (0: one per CPU)."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Write a heat-map PNG of the width over the grid."),
    axis: Optional[str] = typer.Option(None, "--axis", help="Use one axis only (x or y); default: both pooled."),
    alpha_grid: Optional[str] = typer.Option(None, "--alpha-grid", help="LO,HI,N instead of identification.sweep.alpha."),
    beta_grid: Optional[str] = typer.Option(None, "--beta-grid", help="LO,HI,N instead of identification.sweep.beta."),
    trim_quantile: Optional[float] = typer.Option(None, "--trim-quantile", help="As for tbmpc hull (default: the config's)."),
    inflate: Optional[str] = typer.Option(None, "--inflate", help="As for tbmpc hull (default: the config's)."),
    json_out: bool = JSON_OPTION,
) -> None:
    """Choose α, β: the feasible cell with the narrowest tube.

    For every (α, β) of the grid: identify (problem (12)), W, the mRPI outer approximation Z and
    condition (8); the choice is the feasible cell with the smallest position width h_Z(e1) + h_Z(−e1)
    of Z (the paper's rule), written as model.json beside --out.

    Exit 1 when no cell is feasible: sweep.json (every cell) and the heat-map are still written, no
    model.json, and the message (with --json: a JSON object on stdout) names the closest cell, the
    rows of condition (8) it fails and the constraints to widen, checked on that cell.

    \b
    Example:
      tbmpc sweep-alpha-beta data/ident-seed1.mcap data/ident-seed2.mcap -c pipelines/ardrone2.yaml -o build/my/sweep.json -j 2 --plot build/my/heatmap.png
      tbmpc sweep-alpha-beta build/my/dataset.npz -c pipelines/ardrone2.yaml --beta-grid 0.80,0.99,20 -o build/my/sweep.json
    """
    if jobs < 0:
        raise typer.BadParameter("must be >= 0", param_hint="--jobs")
    guard_outputs([out_file(out_path, "--out", ".json", "sweep.json"),
                   out_file(model_out if model_out is not None else out_path.with_name("model.json"),
                            "--model-out", ".json", "model.json"),
                   out_file(plot, "--plot", ".png", "a PNG heat-map")], [*inputs, config])
    cfg = load_config(config)
    alphas, betas = parse_grid(alpha_grid, "alpha"), parse_grid(beta_grid, "beta")
    kwargs = dict(
        model_out=model_out,
        plot=plot,
        jobs=jobs or (os.cpu_count() or 1),
        axis=axis,
        alphas=alphas,
        betas=betas,
        trim_quantile=trim_quantile,
        inflate=parse_margin(inflate),
        warn=out.warn,
    )
    try:
        with progress_bar("sweep", out.progress) as progress:
            run = run_sweep(inputs, cfg, out_path, progress=progress, **kwargs)
    except SweepFailed as err:
        if out.json:
            typer.echo(json.dumps(err.summary, indent=1, default=float))
        raise
    summary = {"out": str(out_path), "model": str(run.model_path), **{k: v for k, v in run.sweep.payload().items() if k != "cells"}}
    summary["chosen"] = run.chosen.summary()
    out.result(summary, _human(run, out_path, plot))
