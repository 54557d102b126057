"""``tbmpc sweep-alpha-beta``: every (α_id, β_id) cell, the choice, ``sweep.json`` (schema
``tbmpc.sweep/1``, its one writer :func:`save_sweep`, its one loader :func:`load_sweep`), the chosen ``model.json`` and the heat-map.

With no feasible cell the sweep is a design that failed (exit 1), not a partial one: ``sweep.json``
(every cell, ``best`` null, ``closest`` and ``remedy``: :class:`tbmpc_cli.ident.sweep.SweepRemedy`) and the
heat-map are still written, no ``model.json`` (one from an earlier run is left as it was), and
:class:`SweepFailed` carries the one line and the JSON summary of the failure.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from tbmpc_cli.core.artifacts import Artifact, load_json_artifact, write_json_artifact
from tbmpc_cli.core.config import Config
from tbmpc_cli.core.progress import Progress
from tbmpc_cli.ident.errors import NoFeasibleCell
from tbmpc_cli.ident.identify import Identification, identify
from tbmpc_cli.ident.sweep import SweepResult, TubeSettings, sweep_alpha_beta
from tbmpc_cli.stages.identify import save_model
from tbmpc_cli.stages.remedies import describe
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


class SweepFailed(NoFeasibleCell):
    """No feasible cell (exit 1), after ``sweep.json`` and the heat-map were written; ``summary`` is the
    failure as ``--json`` prints it: ``error`` (the line), ``exit_code``, the paths written, ``model``
    (null), and the payload of ``sweep.json`` without its cells (``best`` null, ``closest``, ``remedy``)."""

    def __init__(self, message: str, remedy: str | None = None) -> None:
        super().__init__(message, remedy=remedy)
        self.summary: dict[str, Any] = {}


def _failed(err: NoFeasibleCell, result: SweepResult, out: Path, plot: Path | None, model_path: Path,
            prov: Sequence[str | Path]) -> SweepFailed:
    """Write ``sweep.json`` and the heat-map of a sweep without a feasible cell; the error to raise."""
    save_sweep(out, result, prov)
    if plot is not None:
        from tbmpc_cli.stages.figures import plot_sweep

        plot_sweep(result, plot)
    kept = f" ({model_path} is from an earlier run, left as it was)" if model_path.exists() else ""
    wrote = (f"wrote {out} (all {len(result.cells)} cells, none feasible)" + (f" and {plot}" if plot is not None else "")
             + f"; no model.json{kept}")
    failed = SweepFailed(f"{err}; {wrote}", remedy=err.remedy)
    payload = {k: v for k, v in result.payload().items() if k != "cells"}
    failed.summary = {"error": describe(failed), "exit_code": failed.exit_code, "out": str(out),
                      "plot": None if plot is None else str(plot), "model": None, **payload}
    return failed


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
    (default: ``model.json`` beside ``sweep.json``) + the heat-map. No feasible cell: ``sweep.json`` and the
    heat-map, no model, and :class:`SweepFailed` (exit 1) naming the closest cell and the remedy (module
    docstring). A config no cell can use (``controller.K`` stabilises no model) writes nothing (exit 2)."""
    ds = load_inputs(inputs, cfg, warn)
    axes = select_axes(ds, cfg, axis)
    hull = hull_options(cfg, trim_quantile, inflate)
    ic = cfg.identification
    sw = ic.sweep
    result = sweep_alpha_beta(ds, tube_settings(cfg), axes=axes, alphas=sw.grid("alpha") if alphas is None else alphas,
                              betas=sw.grid("beta") if betas is None else betas, hull=hull, jobs=jobs, progress=progress,
                              trim=ic.hover_trim, velocity_input=ic.velocity_input)
    model_path = Path(model_out) if model_out is not None else Path(out).with_name("model.json")
    prov = provenance(inputs, cfg)
    try:
        best = result.require_best()
    except NoFeasibleCell as err:
        raise _failed(err, result, Path(out), None if plot is None else Path(plot), model_path, prov) from None
    chosen = identify(ds, alpha=best.alpha, beta=best.beta, axes=axes, trim=ic.hover_trim, velocity_input=ic.velocity_input)
    chosen.model.extra["sweep"] = {
        "z_position_width": best.z_position_width,
        "z_support": best.z_support,
        "hull": hull.summary(),
        "w_inflate": best.w_inflate,
    }
    if warn is not None:
        for note in result.edge_notes():
            warn(note)
    save_sweep(out, result, prov)
    save_model(model_path, chosen.model, prov)
    if plot is not None:
        from tbmpc_cli.stages.figures import plot_sweep

        plot_sweep(result, plot)
    return SweepRun(sweep=result, chosen=chosen, model_path=model_path)
