"""``tbmpc sets``: model.json + disturbance.json + config -> ``sets.json`` (schema ``tbmpc.sets/2``).

``sets.json`` holds the tube design (:class:`tbmpc_cli.core.design.TubeDesign`,
keys in :mod:`.design_file`); its one writer is :func:`save_sets`, its one
loader :func:`load_sets`, which re-derives Z's faces from the generators and
re-verifies the tightening and both terminal sets. A file of an older schema
is refused, naming the change.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from tbmpc_cli.core.artifacts import load_json_artifact, sha256_file, write_json_artifact
from tbmpc_cli.core.config import Config
from tbmpc_cli.core.design import TubeDesign
from tbmpc_cli.core.errors import SetsError
from tbmpc_cli.sets.design import design_sets
from tbmpc_cli.stages.design_file import design_from, design_payload
from tbmpc_cli.stages.hull import load_disturbance
from tbmpc_cli.stages.identify import load_model

SCHEMA = "tbmpc.sets/2"
#: the schema before the tracking set Ω_t was added: refused with a message naming the change
OLD_SCHEMAS = {"tbmpc.sets/1": "before the tracking law's terminal set Ω_t"}


def save_sets(path: str | Path, d: TubeDesign, inputs: Sequence[str | Path] = ()) -> dict[str, Any]:
    """Write ``sets.json`` atomically; return the document written."""
    return write_json_artifact(path, SCHEMA, design_payload(d, with_law=False, where=str(path)), inputs)


def load_sets(path: str | Path) -> TubeDesign:
    """Load ``sets.json`` and re-verify its design (module docstring); ``inputs`` is its provenance."""
    art = load_json_artifact(path, [SCHEMA, *OLD_SCHEMAS])
    if art.schema in OLD_SCHEMAS:
        raise SetsError(f"{art.path}: schema '{art.schema}' was written by an earlier tbmpc ({OLD_SCHEMAS[art.schema]}); "
                        f"this version reads '{SCHEMA}': rerun tbmpc sets")
    return design_from(art, with_law=False, error=SetsError)


def _require_same_model(model_path: str | Path, disturbance_path: str | Path, recorded_inputs: Any) -> None:
    """W is the hull of one model's residuals W_k = X_{k+1} − A X_k − B U_k (paper (11)): refuse a
    disturbance.json whose provenance (``inputs``: the model is its only ``.json`` input, beside
    datasets and the config) records a model other than ``model_path``. A hand-written W without
    provenance is taken as it is."""
    recorded = [i for i in recorded_inputs if isinstance(i, dict) and str(i.get("path", "")).endswith(".json")] \
        if isinstance(recorded_inputs, list) else []
    if recorded and sha256_file(model_path) not in {i.get("sha256") for i in recorded}:
        raise SetsError(
            f"{disturbance_path}: W was made from the residuals of another model ({recorded[-1].get('path')}, "
            f"since changed or replaced), not {model_path}; rerun tbmpc hull with this model"
        )


def run_sets(model_path: str | Path, disturbance_path: str | Path, cfg: Config, out_path: str | Path) -> TubeDesign:
    """``tbmpc sets``: load model.json and disturbance.json, design, write sets.json atomically
    (nothing is written when the design fails)."""
    model = load_model(model_path)
    if abs(model.tau - cfg.tau) > 1e-12:
        raise SetsError(f"{model_path}: key 'tau' is {model.tau:g} s but the config's tau is {cfg.tau:g} s; re-identify")
    dist = load_disturbance(disturbance_path)
    W = dist.W
    _require_same_model(model_path, disturbance_path, dist.inputs)
    design = design_sets(model, W, cfg.controller, cfg.constraints, cfg.sets)
    inputs = [model_path, disturbance_path] + ([cfg.path] if cfg.path else [])
    save_sets(out_path, design, inputs)
    return design
