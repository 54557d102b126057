"""`tbmpc hull`: the disturbance set W = conv of a model's residuals, with its stated coverage."""

from __future__ import annotations

from pathlib import Path
from typing import Any, List, Optional

import numpy as np
import typer

from tbmpc_cli.cli.options import parse_margin
from tbmpc_cli.core.artifacts import guard_outputs, out_file
from tbmpc_cli.cli.app import JSON_OPTION, app, command, out
from tbmpc_cli.core.config import load_config
from tbmpc_cli.stages.hull import run_hull


@app.command("hull")
@command
def hull_cmd(
    inputs: List[Path] = typer.Argument(..., help="Dataset .npz file(s) (logs too when --config is given)."),
    model: Path = typer.Option(..., "--model", help="model.json (from tbmpc identify or sweep-alpha-beta)."),
    out_path: Path = typer.Option(Path("disturbance.json"), "--out", "-o", help="Where to write disturbance.json."),
    config: Optional[Path] = typer.Option(
        None, "--config", "-c", help="Pipeline config: axes, identification.trim_quantile/inflate/coverage."
    ),
    axis: Optional[str] = typer.Option(None, "--axis", help="Use one axis only (x or y); default: all."),
    trim_quantile: Optional[float] = typer.Option(
        None, "--trim-quantile", help="Drop this fraction of most extreme residuals before the hull (off by default; W then misses them)."
    ),
    inflate: Optional[str] = typer.Option(
        None, "--inflate", help="Margin added to W: m, or m_pos,m_vel,m_tilt (off by default; overrides a coverage)."
    ),
    coverage: Optional[float] = typer.Option(
        None, "--coverage", help="Inflate W by the smallest scaled box whose leave-one-log/segment-out coverage reaches this fraction."
    ),
    holdout: List[Path] = typer.Option(
        [], "--holdout", help="Dataset or log whose residuals are counted against W, never used for it (repeatable)."
    ),
    json_out: bool = JSON_OPTION,
) -> None:
    """W = conv{W_k} of the residuals W_k = X_{k+1} − A X_k − B U_k (paper eq. (11)).

    States the coverage of the W written: the leave-one-out fraction of residuals outside the
    hull of the others (= the fraction that are hull vertices, Efron 1965), the leave-one-log
    (or segment) -out fraction, and with --holdout the held-out residuals outside W; each
    beside the plain hull's figure. --coverage p (or identification.coverage) calibrates the
    margin to a block coverage of p.

    A flat residual cloud is hulled in its affine subspace and reported; such a W has no
    interior and `tbmpc sets` refuses it — add a margin with --inflate or --coverage.

    Example: tbmpc hull build/dataset.npz --model build/model.json --out build/disturbance.json
    """
    guard_outputs([out_file(out_path, "--out", ".json", "disturbance.json")], [*inputs, model, config])
    cfg = load_config(config) if config is not None else None
    if cfg is None and inflate is None and trim_quantile is None and coverage is None:
        out.warn("no --config: W is the bare hull (the config's identification.inflate, coverage and trim_quantile, "
                 "which the sweep applies, are not); pass --config for the sweep's W")
    d = run_hull(inputs, model, out_path, cfg=cfg, axis=axis, trim_quantile=trim_quantile, inflate=parse_margin(inflate),
                 coverage=coverage, holdout=holdout, warn=out.warn)
    np.set_printoptions(precision=4)
    lines = [
        f"wrote {out_path}",
        f"W = conv of {d.n_used} residuals ({d.n_points} recorded): {d.n_vertices} vertices, {d.n_facets} facets",
        "bounding box: " + "  ".join(f"{n} [{lo:.3e}, {hi:.3e}]" for n, lo, hi in zip(("position", "velocity", "tilt"), d.lo, d.hi)),
        *coverage_lines(d.coverage or {}),
        *[f"note: {n}" for n in d.notes],
    ]
    out.result({"out": str(out_path), **d.summary()}, "\n".join(lines))


def _pct(part: dict[str, Any], key: str) -> str:
    f = part.get(f"{key}_fraction")
    return f"{part[key]} of {part['n']} ({100 * f:.3f} %)" if f is not None else "—"


def coverage_lines(c: dict[str, Any]) -> list[str]:
    """The coverage report of disturbance.json as printed lines (W written, then the plain hull)."""
    if not c:
        return []
    lines = []
    loo_w = c.get("loo_outside_W")
    lines.append(f"coverage, leave one out: {100 * c['loo_outside']:.3f} % of the residuals outside the hull of the others "
                 f"(= its {c['loo_vertices']} vertices of {c['n']}, Efron 1965)"
                 + (f"; W written: {100 * loo_w:.3f} %" if loo_w is not None and c.get("inflation") else ""))
    b = c.get("block")
    if b:
        lines.append(f"coverage, leave one {b['by']} out ({b['folds']} folds): outside W {_pct(b, 'outside')}, "
                     f"plain hull {_pct(b, 'plain_outside')}")
    h = c.get("holdout")
    if h:
        axes = h.get("axes")
        on = f" on axis {', '.join(map(str, axes))}" if isinstance(axes, list) and axes else ""
        lines.append(f"coverage, holdout (never used for W){on}: outside W {_pct(h, 'outside')}, "
                     f"plain hull {_pct(h, 'plain_outside')}")
    inf = c.get("inflation")
    if c.get("target") is not None and inf:
        lines.append(f"calibrated to coverage {c['target']:g}: scaled box θ = {inf['theta']:.4g} × σ = "
                     f"[{', '.join(f'{v:.3e}' for v in inf['margin'])}]")
    return lines
