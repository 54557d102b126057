"""`tbmpc export`: the deployable controller (controller.json, optionally C code)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from tbmpc_cli.core.artifacts import guard_outputs, out_dir, out_file
from tbmpc_cli.cli.app import JSON_OPTION, app, command, out
from tbmpc_cli.core.config import load_config


@app.command("export")
@command
def export_cmd(
    sets: Path = typer.Option(..., "--sets", help="sets.json (from tbmpc sets)."),
    config: Path = typer.Option(..., "--config", "-c", help="Pipeline config (controller.N, K, Q, R and the qp_* settings)."),
    out_path: Path = typer.Option(Path("controller.json"), "--out", "-o", help="Where to write controller.json."),
    c_code: Optional[Path] = typer.Option(None, "--c-code", help="Also write the embedded C controller to this folder."),
    precision: Optional[str] = typer.Option(
        None, "--precision", help="Arithmetic of the C law: float64 (default: controller.c_precision) or float32 "
                                  "(the tube designed for its rounding, static memory; needs a C compiler)."),
    json_out: bool = JSON_OPTION,
) -> None:
    """Write the deployable controller (controller.json, C code).

    controller.json holds everything the online Tube-Based MPC law needs, with provenance; load it with
    TubeMPC(load_controller("controller.json"), axis="x") (from tbmpc_cli import TubeMPC, load_controller).
    With --c-code DIR, also the embedded C controller (the same law on DAQP's C library) and a Makefile.

    \b
    Example:
      tbmpc export --sets build/my/sets.json -c pipelines/ardrone2.yaml -o build/my/controller.json --c-code build/my/c
    """
    from tbmpc_cli.stages.export import export_controller

    guard_outputs([out_file(out_path, "--out", ".json", "controller.json"),
                   out_dir(c_code, "--c-code", "the C code", marker="tbmpc_controller.h")], [sets, config])
    result = export_controller(sets, load_config(config), out_path, c_code, precision=precision)
    out.result(result.summary(), result.human())
