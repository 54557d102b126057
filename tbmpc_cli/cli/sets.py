"""`tbmpc sets`: Z, X̄, Ū, P and the terminal set from a model and W."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from tbmpc_cli.core.artifacts import guard_outputs, out_file
from tbmpc_cli.cli.app import JSON_OPTION, app, command, out
from tbmpc_cli.core.config import load_config
from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.stages.sets import run_sets


def _human(d: TubeDesign, path: Path) -> str:
    hz = d.z_axis_support()
    t = d.timings
    lines = [
        f"wrote {path}",
        f"mRPI (Raković 2005 Alg. 1): s = {d.mrpi.s}, alpha = {d.mrpi.alpha:.3e}, epsilon = {d.mrpi.epsilon:g} "
        f"(scaled by {np.round(d.mrpi.scale, 3).tolist()})",
        "Z support   h_Z(+e): " + "  ".join(f"{n} {v:.4f}" for n, v in zip(("pos", "vel", "ang"), hz[0])),
        "            h_Z(-e): " + "  ".join(f"{n} {v:.4f}" for n, v in zip(("pos", "vel", "ang"), hz[1])),
        f"            h_KZ:    {d.mrpi.support(d.K.ravel()):.4f}",
        "X̄: " + ", ".join(
            f"{lo:.4f} <= {n} <= {hi:.4f}" for n, lo, hi in zip(("pos", "vel", "ang"), -d.Xbar.h[3:], d.Xbar.h[:3])
        ),
        f"Ū: {-d.Ubar.h[1]:.4f} <= u <= {d.Ubar.h[0]:.4f}",
        f"terminal set X̄f(0) (MOAS, paper law): {len(d.Xf0.h)} irredundant rows, determination index {d.moas_index}",
        f"tracking set Ω_t over (x̄, θ): {len(d.tracking.omega.h)} irredundant rows, determination index "
        f"{d.tracking.index}; admissible waypoints [{d.tracking.theta_lo:.4f}, {d.tracking.theta_hi:.4f}] m "
        f"(λ_t = {d.tracking.lambda_t:g})",
        f"condition (8) holds; tightest row '{d.tightest_row()['name']}' with slack {d.tightest_row()['slack']:.4f}",
        f"time: mRPI {t.get('mrpi', 0):.3f} s, tightening {t.get('tightening', 0):.3f} s, "
        f"MOAS {t.get('moas', 0):.3f} s, Ω_t {t.get('omega_t', 0):.3f} s, total {t.get('total', 0):.3f} s",
    ]
    return "\n".join(lines)


@app.command("sets")
@command
def sets_cmd(
    model: Path = typer.Option(..., "--model", help="model.json (from tbmpc identify, or hand-written: see README)."),
    disturbance: Path = typer.Option(..., "--disturbance", help="disturbance.json with W (from tbmpc hull)."),
    config: Path = typer.Option(..., "--config", "-c", help="Pipeline config (K, N, Q, R, constraints, sets.epsilon)."),
    out_path: Path = typer.Option(Path("sets.json"), "--out", "-o", help="Where to write sets.json."),
    json_out: bool = JSON_OPTION,
) -> None:
    """The tube Z, X̄ = X ⊖ Z, Ū = U ⊖ KZ, P and the terminal sets.

    Z is the ε-outer mRPI approximation (Raković et al. 2005), P the Lyapunov weight, X̄f(0) the paper
    law's terminal set and Ω_t the tracking law's. Exit 1 when condition (8) fails (the message names
    each failing constraint and by how much).

    \b
    Example:
      tbmpc sets --model build/my/model.json --disturbance build/my/disturbance.json -c pipelines/ardrone2.yaml -o build/my/sets.json
    """
    guard_outputs([out_file(out_path, "--out", ".json", "sets.json")], [model, disturbance, config])
    design = run_sets(model, disturbance, load_config(config), out_path)
    out.result({"out": str(out_path), **design.summary()}, _human(design, out_path))
