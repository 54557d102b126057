"""``tbmpc hull``: dataset + model.json -> ``disturbance.json``, the disturbance set W (schema ``tbmpc.disturbance/1``, docs/design.md §2).

Keys: ``W`` (polytope ``{"H", "h", "vertices"}``: W = {w | H w <= h}), ``n_points``
(residuals it was made from), and the hull report (``n_used``, ``n_vertices``,
``n_facets``, ``trim_quantile``, ``inflate``, ``bbox``, ``notes``, and ``coverage``:
the stated coverage of W, :mod:`tbmpc_cli.ident.coverage`).
Minimal hand-written form (e.g. a box)::

    {"schema": "tbmpc.disturbance/1", "n_points": 0,
     "W": {"H": [[1,0,0],[0,1,0],[0,0,1],[-1,0,0],[0,-1,0],[0,0,-1]],
           "h": [0.001, 0.01, 0.01, 0.001, 0.01, 0.01]}}
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from tbmpc_cli.core.artifacts import MAX_ARTIFACT_BYTES, Artifact, load_json_artifact, sha256_file, write_json_artifact
from tbmpc_cli.core.config import Config
from tbmpc_cli.core.errors import TbmpcError
from tbmpc_cli.core.polytope import Polytope
from tbmpc_cli.ident.coverage import disturbance_set
from tbmpc_cli.ident.errors import IdentError
from tbmpc_cli.ident.hull import Disturbance
from tbmpc_cli.ident.sweep import HullOptions
from tbmpc_cli.stages.design_file import recorded_inputs
from tbmpc_cli.stages.identify import load_model
from tbmpc_cli.stages.inputs import (hull_options, load_inputs_with_sources, provenance, refuse_shared_sources,
                                     select_axes)

SCHEMA = "tbmpc.disturbance/1"
#: a hull of residuals has at most a few hundred facets; far more is not a W of this tool
MAX_FACETS = 100_000


def save_disturbance(
    path: str | Path, W: Polytope, n_points: int, report: Mapping[str, Any] | None = None, inputs: Sequence[str | Path] = ()
) -> None:
    payload: dict[str, Any] = dict(report or {})
    payload.update({"W": W.to_dict(), "n_points": int(n_points)})
    write_json_artifact(path, SCHEMA, payload, inputs)


@dataclass
class DisturbanceFile:
    """``disturbance.json`` as loaded: W, and the checked document (``n_points``, the hull report with
    its ``coverage``, the recorded ``inputs``)."""

    W: Polytope
    doc: Artifact

    @property
    def inputs(self) -> list[dict[str, Any]]:
        return recorded_inputs(self.doc)


def load_disturbance(path: str | Path) -> DisturbanceFile:
    """``disturbance.json``: W bounded, 3-dimensional, containing its vertices (else an error naming the key)."""
    art = load_json_artifact(path, SCHEMA)
    raw = art.mapping("W")
    W = Polytope.from_dict(raw, where=f"{art.path}: key 'W'", dim=3)
    if len(W.h) > MAX_FACETS or (W.vertices is not None and len(W.vertices) > MAX_FACETS):
        raise IdentError(f"{art.path}: key 'W': more than {MAX_FACETS} rows or vertices; not a disturbance set of tbmpc")
    if W.vertices is None and not W.is_bounded():
        raise IdentError(f"{art.path}: key 'W': the polytope is unbounded; W must be a bounded set (regenerate it with `tbmpc hull`)")
    return DisturbanceFile(W, art)


def stated_coverage(artifact: str | Path, depth: int = 3) -> tuple[dict[str, Any], Path] | None:
    """The ``coverage`` that ``tbmpc hull`` stated for the W an artifact was made from, and its file.

    Follows the provenance (``inputs``: path and sha256) from ``artifact`` (e.g. controller.json →
    sets.json → disturbance.json) up to ``depth`` links; an input is found at its recorded path or,
    failing that, by name beside the file that records it, and only when its sha256 matches. None
    when no such disturbance.json is found or it states no coverage.
    """
    path = Path(artifact)
    try:  # disturbance.json through its loader; any other artifact only for its frame's provenance
        schema = _tbmpc_schema(path)
        art = load_disturbance(path).doc if schema == SCHEMA else load_json_artifact(path, schema)
    except (TbmpcError, OSError, ValueError):
        return None
    if art.get("schema") == SCHEMA:
        cov = art.get("coverage")
        return (cov, path) if isinstance(cov, dict) else None
    if depth <= 0:
        return None
    inputs = art.get("inputs")
    for rec in inputs if isinstance(inputs, list) else []:
        if not (isinstance(rec, dict) and isinstance(rec.get("path"), str) and str(rec["path"]).endswith(".json")):
            continue
        for cand in (Path(rec["path"]), path.parent / Path(rec["path"]).name):
            try:
                if cand.is_file() and sha256_file(cand) == rec.get("sha256"):
                    found = stated_coverage(cand, depth - 1)
                    if found is not None:
                        return found
                    break
            except OSError:
                continue
    return None


def _tbmpc_schema(path: Path) -> str:
    """The ``schema`` a tbmpc JSON artifact names (loaded again, checked, by load_json_artifact)."""
    if path.stat().st_size > MAX_ARTIFACT_BYTES:
        raise ValueError("too large")
    doc = json.loads(path.read_text(encoding="utf-8"))
    schema = doc.get("schema") if isinstance(doc, dict) else None
    if not (isinstance(schema, str) and schema.startswith("tbmpc.")):
        raise ValueError("not a tbmpc artifact")
    return schema


def run_hull(
    inputs: Sequence[str | Path],
    model_path: str | Path,
    out: str | Path,
    *,
    cfg: Config | None = None,
    axis: str | None = None,
    trim_quantile: float | None = None,
    inflate: Sequence[float] | None = None,
    coverage: float | None = None,
    holdout: Sequence[str | Path] = (),
    warn: Callable[[str], None] | None = None,
) -> Disturbance:
    """``tbmpc hull``: W = conv of the model's residuals on the dataset (trimmed / inflated / calibrated
    to a coverage), with its coverage report (:mod:`tbmpc_cli.ident.coverage`; ``holdout``: datasets or logs counted
    against W, never used for it, refused when they share a log or dataset with ``inputs`` by sha256:
    :func:`~tbmpc_cli.stages.inputs.refuse_shared_sources`), written to ``disturbance.json``."""
    ds, train_sources = load_inputs_with_sources(inputs, cfg, warn)
    model = load_model(model_path)
    opts = hull_options(cfg, trim_quantile, inflate, coverage) if cfg is not None else HullOptions(
        trim_quantile=trim_quantile or 0.0, inflate=tuple(inflate) if inflate is not None else (0.0, 0.0, 0.0),  # type: ignore[arg-type]
        coverage=coverage,
    )
    axes = select_axes(ds, cfg, axis)
    held = None
    if holdout:
        held, held_sources = load_inputs_with_sources(holdout, cfg, warn)
        refuse_shared_sources(train_sources, held_sources)
    dist = disturbance_set(ds, model, axes, trim_quantile=opts.trim_quantile, inflate=opts.inflate,
                           coverage=opts.coverage, holdout=held)
    report = dist.summary()
    report["axes"] = axes
    if holdout and report["coverage"]["holdout"] is not None:
        report["coverage"]["holdout"]["inputs"] = [str(h) for h in holdout]
    save_disturbance(out, dist.W, dist.n_points, report, [*provenance(inputs, cfg), *holdout, model_path])
    return dist
