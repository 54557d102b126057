"""``tbmpc ingest LOG... --config CFG --out dataset.npz``: flight logs -> dataset.npz + dataset.json."""

from __future__ import annotations

from pathlib import Path
from typing import List

import typer

from tbmpc_cli.core.artifacts import guard_outputs, out_file
from tbmpc_cli.cli.app import JSON_OPTION, app, command, out
from tbmpc_cli.stages.progress import progress_bar
from tbmpc_cli.core.config import load_config
from tbmpc_cli.stages.ingest import json_path, run_ingest


@app.command("ingest")
@command
def ingest_cmd(
    logs: List[Path] = typer.Argument(..., metavar="LOG", help="Flight logs: .mcap, PX4 .ulg, ROS 1 .bag, or ROS 2 bag directories."),
    config: Path = typer.Option(..., "--config", "-c", help="Pipeline config (YAML), e.g. pipelines/ardrone2.yaml."),
    out_path: Path = typer.Option(Path("dataset.npz"), "--out", "-o", help="Dataset to write (.npz; .json beside it)."),
    recover: bool = typer.Option(False, "--recover", help="Salvage truncated/corrupt MCAP and ULog logs (with a warning)."),
    estimate_delay: bool = typer.Option(False, "--estimate-delay",
                                        help="Estimate the input delay (best fit of the tilt row, 0-0.3 s) and apply it."),
    json_out: bool = JSON_OPTION,
) -> None:
    """Resample flight logs onto the τ grid (dataset.npz).

    Reads the config's topics of each log and writes per axis the state X = [position, velocity, tilt]
    in the control frame and the command U on the uniform τ grid, with the segments and the flags of
    samples not to identify from (dataset.json beside it says what was read and flagged).

    \b
    Example:
      tbmpc ingest data/ident-seed1.mcap data/ident-seed2.mcap -c pipelines/ardrone2.yaml -o build/my/dataset.npz
    """
    guard_outputs([out_file(out_path, "--out", ".npz", "the dataset"),
                   out_file(json_path(out_path), "--out", ".json", "the dataset's description")], [config, *logs])
    cfg = load_config(config)
    with progress_bar("reading logs", out.progress) as progress:
        ds = run_ingest(logs, cfg, out_path, recover=recover, estimate_delay=estimate_delay, progress=progress,
                        warn=out.warn)
    c = ds.meta["counts"]
    summary = {"dataset": str(out_path), "meta": str(json_path(out_path)), "samples": c["samples"],
               "valid": c["valid"], "usable_pairs": c["usable_pairs"], "segments": len(ds.meta["segments"]),
               "flagged": c["flagged"], "sign_check": {a: r.get("ok") for a, r in ds.meta["sign_check"].items()},
               "input_delay": ds.meta["input_delay"], "warnings": ds.meta["warnings"]}
    flagged = ", ".join(f"{k} {v}" for k, v in c["flagged"].items() if v) or "none"
    text = (f"wrote {out_path}: {c['samples']} samples ({c['valid']} valid, {c['usable_pairs']} usable pairs) "
            f"in {len(ds.meta['segments'])} segment(s) from {len(logs)} log(s); flagged: {flagged}")
    est = ds.meta["input_delay"].get("estimate")
    if est is not None and est.get("delay_s") is not None:
        conf = est["rms_at_configured"]
        text = (f"input delay {est['delay_s']:.3f} s (best fit of the tilt row over {est['range_s'][0]:g}-"
                f"{est['range_s'][1]:g} s: residual RMS {est['rms_at_estimate']:.5f} against "
                f"{conf:.5f} at log.command.delay = {est['configured_s']:g} s); applied: set "
                f"log.command.delay: {est['delay_s']:.3f} to keep it\n" + text)
    out.result(summary, text)
