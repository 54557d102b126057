"""`tbmpc run`: the whole pipeline into one build folder, skipping up-to-date stages."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from tbmpc_cli.cli.app import JSON_OPTION, app, command, out
from tbmpc_cli.core.config import load_config
from tbmpc_cli.stages.pipeline import STAGE_NAMES, run_pipeline


@app.command("run")
@command
def run_cmd(
    config: Path = typer.Argument(..., metavar="CONFIG", help="Pipeline config, e.g. pipelines/ardrone2.yaml."),
    build: Optional[Path] = typer.Option(None, "--out", "-o", "--build",
                                         help="Build folder (default build/NAME of the config); --build is the same."),
    start: Optional[str] = typer.Option(None, "--from", help=f"Re-run from this stage on: {', '.join(STAGE_NAMES)}."),
    json_out: bool = JSON_OPTION,
) -> None:
    """Run the whole pipeline into one build folder.

    The stages ingest, sweep, hull, sets, export, simulate, replay and report run in order, with the
    logs, the validation flight and the C code of the config's run: section; a stage whose input files
    and config sections are unchanged is skipped. Exit 1 when the validation replay finds a violation
    (after writing the report).

    \b
    Example:
      tbmpc run pipelines/ardrone2.yaml                 # into build/ardrone2
      tbmpc run pipelines/ardrone2.yaml -o build/my -q
      tbmpc run pipelines/ardrone2.yaml -o build/my --from sets
    """
    result = run_pipeline(load_config(config), build, start=start, say=out.info, warn=out.warn, progress=out.progress)
    summary = {"build": str(result.build), "report": str(result.report),
               "stages": [{"name": s.name, "status": s.status, "seconds": round(s.seconds, 3), "summary": s.summary}
                          for s in result.stages]}
    ran = [s for s in result.stages if s.status == "ran"]
    total = sum(s.seconds for s in result.stages)
    out.result(summary, f"{len(ran)} stage(s) ran, {len(result.stages) - len(ran)} skipped, {total:.1f} s in all")
