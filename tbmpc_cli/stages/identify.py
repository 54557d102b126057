"""``tbmpc identify``: logs or datasets -> ``model.json`` (schema ``tbmpc.model/1``).

``model.json`` holds the identified linear model (2) X⁺ = A X + B U + W
(:class:`tbmpc_cli.core.model.LinearModel`, docs/design.md §2); its one writer
is :func:`save_model`, its one loader :func:`load_model`. Minimal
hand-written form (e.g. the paper's published model)::

    {"schema": "tbmpc.model/1", "tau": 0.05,
     "A": [[1, 0.049, 0.0524], [0, 0.97, 0.4294], [0, 0, 0.9389]],
     "B": [[0.005], [0.01], [0.0695]]}

``alpha``, ``beta``, ``n_samples`` and ``residual_rms`` are written by
``tbmpc identify`` and optional on input. ``B`` may be given as 3 numbers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

from tbmpc_cli.core.artifacts import load_json_artifact, write_json_artifact
from tbmpc_cli.core.config import Config
from tbmpc_cli.core.model import LinearModel
from tbmpc_cli.stages.design_file import recorded_inputs
from tbmpc_cli.ident.identify import Identification, identify
from tbmpc_cli.stages.inputs import load_inputs, provenance, select_axes

SCHEMA = "tbmpc.model/1"


def save_model(path: str | Path, model: LinearModel, inputs: Sequence[str | Path] = ()) -> None:
    write_json_artifact(path, SCHEMA, model.payload(), inputs)


def load_model(path: str | Path) -> LinearModel:
    """``model.json``'s model, with the provenance it records (``inputs``)."""
    art = load_json_artifact(path, SCHEMA)
    A = art.array("A", (3, 3))
    B = art.array("B")
    if B.size != 3:
        raise art.error("B", f"expected 3 entries (3×1), got shape {B.shape}")
    rms = art.array("residual_rms", (3,)) if "residual_rms" in art else None
    opt = {k: art.number(k) for k in ("alpha", "beta") if k in art}
    return LinearModel(
        tau=art.number("tau", positive=True),
        A=A,
        B=B.reshape(3, 1),
        n_samples=art.integer("n_samples", minimum=0) if "n_samples" in art else 0,
        residual_rms=rms,
        inputs=recorded_inputs(art),
        **opt,
    )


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
    ic = cfg.identification
    result = identify(ds, alpha=ic.alpha if alpha is None else alpha, beta=ic.beta if beta is None else beta,
                      axes=select_axes(ds, cfg, axis), trim=ic.hover_trim, velocity_input=ic.velocity_input)
    save_model(out, result.model, provenance(inputs, cfg))
    return result
