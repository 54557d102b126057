"""`tbmpc replay`: did a validation flight stay inside the guarantees?"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from tbmpc_cli.core.artifacts import guard_outputs, out_dir, out_file
from tbmpc_cli.cli.app import JSON_OPTION, app, command, out
from tbmpc_cli.stages.progress import progress_bar
from tbmpc_cli.core.config import load_config
from tbmpc_cli.core.errors import CheckFailed
from tbmpc_cli.replay.checks import flight_sentence
from tbmpc_cli.replay.data import SECTIONS
from tbmpc_cli.stages.replay import ReplayResult, figure_names, run_replay

LABELS = {
    "disturbance": "disturbance  W_k^m ∈ W",
    "tube": "tube         X_k − X̄_k ∈ Z",
    "state_constraints": "state        X_k ∈ X",
    "input_constraints": "input        U_k ∈ U",
}


def _human(r: ReplayResult, path: Path) -> str:
    lines = [f"wrote {path}"]
    nom = f"nominal trajectory: {r.nominal_source}"
    if r.rebuild_max_diff is not None:
        nom += f" (rebuilt from /tbmpc/reference: max difference {r.rebuild_max_diff:.2e})"
    lines.append(nom)
    for name in SECTIONS:
        s = r.sections[name]
        pct = 100.0 * s.inside / s.total if s.total else 100.0
        lines.append(f"{LABELS[name]}: {s.inside}/{s.total} inside ({pct:.1f} %), max excess {s.max_excess:.3g}, "
                     f"{len(s.events)} event(s)")
        for e in s.events[:5]:
            lines.append(f"    axis {e['axis']} k = {e['k']} t = {e['t']:.2f} s excess {e['excess']:.3g}")
        if len(s.events) > 5:
            lines.append(f"    ... {len(s.events) - 5} more in {path}")
    flown = flight_sentence(r.flight)
    if flown:
        lines.append(f"validation flight: {flown}")
    v = r.verdict
    lines.append(f"guarantee (X, U, tube Z): {v.guarantee_sentence()}")
    lines.append(f"coverage of W: {v.coverage.sentence()}")
    for name, p in r.figures.items():
        lines.append(f"figure {name}: {p}")
    lines.append("verdict: PASS" if v.ok else "verdict: FAIL — " + "; ".join(v.reasons()))
    return "\n".join(lines)


@app.command("replay")
@command
def replay_cmd(
    log: Path = typer.Argument(..., metavar="LOG", help="Validation flight log (.mcap, .bag or ROS 2 bag directory)."),
    controller: Path = typer.Option(..., "--controller", help="controller.json (from tbmpc export)."),
    config: Path = typer.Option(..., "--config", "-c", help="Pipeline config (log topics, τ, constraints)."),
    out_path: Path = typer.Option(Path("replay.json"), "--out", "-o", help="Where to write replay.json."),
    figures: Optional[Path] = typer.Option(None, "--figures", help="Folder for the paper's figures 1–4."),
    svg: bool = typer.Option(False, "--svg", help="Write the figures as SVG instead of PNG."),
    json_out: bool = JSON_OPTION,
) -> None:
    """Check a validation flight against the guarantees.

    Four checks on the controlled, valid samples of the log: W_k^m ∈ W, X_k − X̄_k ∈ Z, X_k ∈ X and
    U_k ∈ U, the nominal trajectory taken from /tbmpc/nominal or rebuilt from /tbmpc/reference.

    Exit 0 when the guarantee holds (X, U and the tube on every step) and the residuals outside W are
    consistent with W's stated coverage (one-sided binomial test at 0.01); 1 when either fails (gate a
    release on it); 2 for bad input.

    \b
    Example:
      tbmpc replay build/my/validation.mcap --controller build/my/controller.json -c pipelines/ardrone2.yaml -o build/my/replay.json --figures build/my/figures
    """
    fmt = "svg" if svg else "png"
    guard_outputs([out_file(out_path, "--out", ".json", "replay.json"),
                   out_dir(figures, "--figures", "the figures", files=figure_names(fmt))], [log, controller, config])
    with progress_bar("reading the log", out.progress) as progress:
        result = run_replay(log, controller, load_config(config), out_path, figures=figures,
                            fmt=fmt, on_warning=out.warn, progress=progress)
    out.result({"out": str(out_path), **result.summary()}, _human(result, out_path))
    if not result.ok:
        raise CheckFailed(f"{log}: {'; '.join(result.verdict.reasons())} (see {out_path})")
