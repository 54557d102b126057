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
from typing import Any, Callable, Sequence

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
    extra = _identification_report(art)
    return LinearModel(
        tau=art.number("tau", positive=True),
        A=A,
        B=B.reshape(3, 1),
        n_samples=art.integer("n_samples", minimum=0) if "n_samples" in art else 0,
        residual_rms=rms,
        inputs=recorded_inputs(art),
        extra=extra,
        **opt,
    )


def _identification_report(art: Any) -> dict[str, Any]:
    """The trim and b_v report of a model.json (tbmpc_cli.ident.identify), checked: finite numbers of the
    right shapes (an older model.json has neither: {})."""
    out: dict[str, Any] = {}
    if "trim" in art:
        trim = art.mapping("trim")
        per_axis = trim.get("per_axis", {})
        if not isinstance(per_axis, dict) or not set(per_axis) <= {"x", "y"}:
            raise art.error("trim", "per_axis must map the axes x, y to their trim")
        checked = {}
        for a, t in per_axis.items():
            if not isinstance(t, dict):
                raise art.error("trim", f"per_axis.{a} must be a mapping")
            c = art.array("trim", (3,), value=t.get("c"))
            tilt = t.get("hover_tilt_rad")
            tilt = None if tilt is None else float(art.array("trim", (), value=tilt))
            checked[a] = {"c": c.tolist(), "hover_tilt_rad": tilt,
                          "shift_over_W_half_width": art.array("trim", (3,), value=t.get("shift_over_W_half_width")).tolist()}
        out["trim"] = {"enabled": bool(trim.get("enabled", True)), "kept_in_W": True, "per_axis": checked}
    if "velocity_input" in art:
        vi = art.mapping("velocity_input")
        rep: dict[str, Any] = {"b_v_free": bool(vi.get("b_v_free", True))}
        for k in ("a_vphi_over_g_tau", "b_v_over_g_tau"):
            rep[k] = float(art.array("velocity_input", (), value=vi.get(k)))
        rep["horizon"] = int(art.array("velocity_input", (), value=vi.get("horizon", 20)))
        for k in ("multi_step_rms_b_v_free", "multi_step_rms_b_v_zero"):
            rep[k] = None if vi.get(k) is None else art.array("velocity_input", (3,), value=vi.get(k)).tolist()
        out["velocity_input"] = rep
    if "validation" in art:
        val = art.mapping("validation")
        held = {"split": str(val.get("split", "")),
                "horizon": int(art.array("validation", (), value=val.get("horizon", 20)))}
        for k in ("one_step_rms", "multi_step_rms"):
            held[k] = None if val.get(k) is None else art.array("validation", (3,), value=val.get(k)).tolist()
        out["validation"] = held
    return out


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
