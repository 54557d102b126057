"""`tbmpc identify`: (A, B) by problem (12) from logs or datasets."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import numpy as np
import typer

from tbmpc_cli.core.artifacts import guard_outputs, out_file
from tbmpc_cli.cli.app import JSON_OPTION, app, command, out
from tbmpc_cli.core.config import load_config
from tbmpc_cli.ident.identify import Identification
from tbmpc_cli.stages.identify import run_identify

STATES = ("position", "velocity", "tilt")


def _vec(v: np.ndarray, fmt: str = "{:.3e}") -> str:
    return "  ".join(f"{n} {fmt.format(x)}" for n, x in zip(STATES, v))


def describe(r: Identification) -> list[str]:
    """Human lines for an identification (shared with sweep-alpha-beta)."""
    m = r.model
    lines = [f"(12) on {m.n_samples} one-step pairs from axes {', '.join(r.axes)}, α = {m.alpha:g}, β = {m.beta:g}"]
    lines += ["A = " + np.array2string(m.A, precision=5, suppress_small=True).replace("\n", "\n    ")]
    lines += ["B = " + np.array2string(m.B.ravel(), precision=5, suppress_small=True)]
    lines += [f"residual RMS:       {_vec(m.residual_rms)}"]
    v = r.validation
    if v is not None:
        lines += [f"held out ({v.split}; {v.n_pairs} pairs, model refitted on {v.n_train_pairs}):"]
        lines += [f"  one-step RMS:     {_vec(v.one_step_rms)}"]
        if v.multi_step_rms is not None:
            lines += [f"  {v.horizon}-step RMS:     {_vec(v.multi_step_rms)}  ({v.n_windows} windows)"]
    trim = m.extra.get("trim", {})
    for a, t in trim.get("per_axis", {}).items():
        tilt = t["hover_tilt_rad"]
        lines += [f"trim {a} (kept in W): c = " + "  ".join(f"{n} {c:+.2e}" for n, c in zip(STATES, t["c"]))
                  + (f"  (hover tilt {tilt:+.4f} rad)" if tilt is not None else "")]
    vi = m.extra.get("velocity_input")
    if vi:
        lines += [f"tilt credit: a_vφ/(gτ) {vi['a_vphi_over_g_tau']:.3f}, b_v/(gτ) {vi['b_v_over_g_tau']:.3f}"
                  + ("" if vi["b_v_free"] else " (b_v fixed at 0: identification.velocity_input: false)")]
        free, zero = vi.get("multi_step_rms_b_v_free"), vi.get("multi_step_rms_b_v_zero")
        if free is not None and zero is not None:
            lines += [f"  held-out {vi['horizon']}-step position RMS: b_v free {free[0]:.3e}, b_v = 0 {zero[0]:.3e}"]
    if r.active:
        lines += ["on a bound: " + ", ".join(r.active)]
    lines += [f"note: {n}" for n in r.notes]
    return lines


@app.command("identify")
@command
def identify_cmd(
    inputs: List[Path] = typer.Argument(..., metavar="INPUT", help="Flight logs (ingested on the fly) and/or dataset .npz files."),
    config: Path = typer.Option(..., "--config", "-c", help="Pipeline config (tau, log topics, identification.alpha/beta)."),
    out_path: Path = typer.Option(Path("model.json"), "--out", "-o", help="Where to write model.json."),
    alpha: Optional[float] = typer.Option(None, "--alpha", help="Upper bound on a_v (default: identification.alpha)."),
    beta: Optional[float] = typer.Option(None, "--beta", help="Upper bound on a_φ (default: identification.beta)."),
    axis: Optional[str] = typer.Option(None, "--axis", help="Use one axis only (x or y); default: both pooled."),
    json_out: bool = JSON_OPTION,
) -> None:
    """Identify A, B for given α, β (problem (12)).

    Fits X⁺ = A X + B U + W with the paper's structure and bounds (a_v ≤ α, a_φ ≤ β, every coefficient ≥ 0)
    on logs (ingested on the fly) or datasets. Prints A, B, the residual RMS per state and the held-out
    one-step and 20-step prediction errors (split by segment: every 5th segment held out; README.md).

    \b
    Example:
      tbmpc identify data/ident-seed1.mcap data/ident-seed2.mcap -c pipelines/ardrone2.yaml -o build/my/model.json
      tbmpc identify build/my/dataset.npz -c pipelines/ardrone2.yaml --alpha 0.95 --beta 0.95 --axis x -o build/my/m.json
    """
    guard_outputs([out_file(out_path, "--out", ".json", "model.json")], [*inputs, config])
    r = run_identify(inputs, load_config(config), out_path, alpha=alpha, beta=beta, axis=axis, warn=out.warn)
    out.result({"out": str(out_path), **r.summary()}, "\n".join([f"wrote {out_path}", *describe(r)]))
