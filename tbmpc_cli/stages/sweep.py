"""``tbmpc sweep-alpha-beta``: every (α_id, β_id) cell, the choice, ``sweep.json`` (schema
``tbmpc.sweep/1``, its one writer :func:`save_sweep`, its one loader :func:`load_sweep`), the chosen ``model.json`` and the heat-map."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from tbmpc_cli.core.artifacts import Artifact, load_json_artifact, write_json_artifact
from tbmpc_cli.core.config import Config
from tbmpc_cli.core.progress import Progress
from tbmpc_cli.ident.identify import Identification, identify
from tbmpc_cli.ident.sweep import SweepResult, TubeSettings, sweep_alpha_beta
from tbmpc_cli.stages.identify import save_model
from tbmpc_cli.stages.inputs import hull_options, load_inputs, provenance, select_axes

SCHEMA = "tbmpc.sweep/1"


def tube_settings(cfg: Config) -> TubeSettings:
    """What the sweep's tubes take from the config: ``controller.K``, ``constraints``, ``sets``."""
    return TubeSettings(K=tuple(cfg.controller.K), constraints=cfg.constraints, sets=cfg.sets)


def save_sweep(path: str | Path, result: SweepResult, inputs: Sequence[str | Path] = ()) -> dict[str, Any]:
    """Write ``sweep.json`` atomically."""
    return write_json_artifact(path, SCHEMA, result.payload(), inputs)


def load_sweep(path: str | Path) -> Artifact:
    """``sweep.json`` (schema and checksum checked); its cells are read by the report, which shows them as they are."""
    return load_json_artifact(path, SCHEMA)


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
    hull = hull_options(cfg, trim_quantile, inflate)
    sw = cfg.identification.sweep
    result = sweep_alpha_beta(ds, tube_settings(cfg), axes=axes, alphas=sw.grid("alpha") if alphas is None else alphas,
                              betas=sw.grid("beta") if betas is None else betas, hull=hull, jobs=jobs, progress=progress)
    best = result.require_best()
    chosen = identify(ds, alpha=best.alpha, beta=best.beta, axes=axes)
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
    prov = provenance(inputs, cfg)
    save_sweep(out, result, prov)
    save_model(model_path, chosen.model, prov)
    if plot is not None:
        from tbmpc_cli.stages.figures import plot_sweep

        plot_sweep(result, plot)
    return SweepRun(sweep=result, chosen=chosen, model_path=model_path)
