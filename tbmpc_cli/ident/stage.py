"""The library side of ``tbmpc identify``, ``tbmpc sweep-alpha-beta`` and ``tbmpc hull``:
read the inputs, compute, write the artifacts (atomically, only once everything succeeded)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from tbmpc_cli.core.config import Config
from tbmpc_cli.ident.data import load_inputs, select_axes
from tbmpc_cli.ident.disturbance import save_disturbance
from tbmpc_cli.ident.coverage import disturbance_set
from tbmpc_cli.ident.hull import Disturbance
from tbmpc_cli.ident.identify import Identification, identify
from tbmpc_cli.core.model import load_model, save_model
from tbmpc_cli.ident.sweep import HullOptions, Progress, SweepResult, sweep_alpha_beta
from tbmpc_cli.core.artifacts import write_json_artifact

SWEEP_SCHEMA = "tbmpc.sweep/1"


def _provenance(inputs: Sequence[str | Path], cfg: Config | None) -> list[str | Path]:
    return [*inputs, *([cfg.path] if cfg is not None and cfg.path and Path(cfg.path).is_file() else [])]


def run_identify(
    inputs: Sequence[str | Path],
    cfg: Config,
    out: str | Path,
    *,
    alpha: float | None = None,
    beta: float | None = None,
    axis: str | None = None,
    warn: Callable[[str], None] | None = None,
) -> Identification:
    """``tbmpc identify``: solve (12) on the pooled inputs and write ``model.json``."""
    ds = load_inputs(inputs, cfg, warn)
    result = identify(ds, cfg, alpha=alpha, beta=beta, axes=select_axes(ds, cfg, axis))
    save_model(out, result.model, _provenance(inputs, cfg))
    return result


@dataclass
class SweepRun:
    sweep: SweepResult
    chosen: Identification
    model_path: Path


def run_sweep(
    inputs: Sequence[str | Path],
    cfg: Config,
    out: str | Path,
    *,
    model_out: str | Path | None = None,
    plot: str | Path | None = None,
    jobs: int = 1,
    axis: str | None = None,
    alphas: Sequence[float] | None = None,
    betas: Sequence[float] | None = None,
    trim_quantile: float | None = None,
    inflate: Sequence[float] | None = None,
    progress: Progress | None = None,
    warn: Callable[[str], None] | None = None,
) -> SweepRun:
    """``tbmpc sweep-alpha-beta``: every cell, the choice, ``sweep.json`` + the chosen ``model.json``
    (default: ``model.json`` beside ``sweep.json``) + the heat-map. No feasible cell: :class:`NoFeasibleCell`
    (exit 1) and nothing written."""
    ds = load_inputs(inputs, cfg, warn)
    axes = select_axes(ds, cfg, axis)
    hull = HullOptions.from_config(cfg, trim_quantile, inflate)
    result = sweep_alpha_beta(ds, cfg, axes=axes, alphas=alphas, betas=betas, hull=hull, jobs=jobs, progress=progress)
    best = result.require_best()
    chosen = identify(ds, cfg, alpha=best.alpha, beta=best.beta, axes=axes)
    chosen.model.extra["sweep"] = {
        "z_position_width": best.z_position_width,
        "z_support": best.z_support,
        "hull": hull.summary(),
        "w_inflate": best.w_inflate,
    }
    if warn is not None:
        for note in result.edge_notes():
            warn(note)
    model_path = Path(model_out) if model_out is not None else Path(out).with_name("model.json")
    prov = _provenance(inputs, cfg)
    write_json_artifact(out, SWEEP_SCHEMA, result.payload(), prov)
    save_model(model_path, chosen.model, prov)
    if plot is not None:
        from tbmpc_cli.ident.heatmap import plot_sweep

        plot_sweep(result, plot)
    return SweepRun(sweep=result, chosen=chosen, model_path=model_path)


def run_hull(
    inputs: Sequence[str | Path],
    model_path: str | Path,
    out: str | Path,
    *,
    cfg: Config | None = None,
    axis: str | None = None,
    trim_quantile: float | None = None,
    inflate: Sequence[float] | None = None,
    coverage: float | None = None,
    holdout: Sequence[str | Path] = (),
    warn: Callable[[str], None] | None = None,
) -> Disturbance:
    """``tbmpc hull``: W = conv of the model's residuals on the dataset (trimmed / inflated / calibrated
    to a coverage), with its coverage report (:mod:`.coverage`; ``holdout``: datasets or logs counted
    against W, never used for it), written to ``disturbance.json``."""
    ds = load_inputs(inputs, cfg, warn)
    model = load_model(model_path)
    opts = HullOptions.from_config(cfg, trim_quantile, inflate, coverage) if cfg is not None else HullOptions(
        trim_quantile=trim_quantile or 0.0, inflate=tuple(inflate) if inflate is not None else (0.0, 0.0, 0.0),  # type: ignore[arg-type]
        coverage=coverage,
    )
    axes = select_axes(ds, cfg, axis)
    held = load_inputs(holdout, cfg, warn) if holdout else None
    dist = disturbance_set(ds, model, axes, trim_quantile=opts.trim_quantile, inflate=opts.inflate,
                           coverage=opts.coverage, holdout=held)
    report = dist.summary()
    report["axes"] = axes
    if holdout and report["coverage"]["holdout"] is not None:
        report["coverage"]["holdout"]["inputs"] = [str(h) for h in holdout]
    save_disturbance(out, dist.W, dist.n_points, report, [*_provenance(inputs, cfg), *holdout, model_path])
    return dist
