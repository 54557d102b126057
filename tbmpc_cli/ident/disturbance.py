"""``disturbance.json``: the disturbance set W (schema ``tbmpc.disturbance/1``, DESIGN.md §2).

Keys: ``W`` (polytope ``{"H", "h", "vertices"}``: W = {w | H w <= h}), ``n_points``
(residuals it was made from), and the hull report (``n_used``, ``n_vertices``,
``n_facets``, ``trim_quantile``, ``inflate``, ``bbox``, ``notes``).
Minimal hand-written form (e.g. a box)::

    {"schema": "tbmpc.disturbance/1", "n_points": 0,
     "W": {"H": [[1,0,0],[0,1,0],[0,0,1],[-1,0,0],[0,-1,0],[0,0,-1]],
           "h": [0.001, 0.01, 0.01, 0.001, 0.01, 0.01]}}
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from tbmpc_cli.artifacts import load_json_artifact, write_json_artifact
from tbmpc_cli.ident.errors import IdentError
from tbmpc_cli.sets.polytope import Polytope

SCHEMA = "tbmpc.disturbance/1"
#: a hull of residuals has at most a few hundred facets; far more is not a W of this tool
MAX_FACETS = 100_000


def save_disturbance(
    path: str | Path, W: Polytope, n_points: int, report: Mapping[str, Any] | None = None, inputs: Sequence[str | Path] = ()
) -> None:
    payload: dict[str, Any] = dict(report or {})
    payload.update({"W": W.to_dict(), "n_points": int(n_points)})
    write_json_artifact(path, SCHEMA, payload, inputs)


def load_disturbance(path: str | Path) -> Polytope:
    """W from ``disturbance.json``; bounded, 3-dimensional, containing its vertices (else error naming the key)."""
    art = load_json_artifact(path, SCHEMA)
    raw = art.mapping("W")
    W = Polytope.from_dict(raw, where=f"{art.path}: key 'W'", dim=3)
    if len(W.h) > MAX_FACETS or (W.vertices is not None and len(W.vertices) > MAX_FACETS):
        raise IdentError(f"{art.path}: key 'W': more than {MAX_FACETS} rows or vertices; not a disturbance set of tbmpc")
    if W.vertices is None and not W.is_bounded():
        raise IdentError(f"{art.path}: key 'W': the polytope is unbounded; W must be a bounded set (regenerate it with `tbmpc hull`)")
    return W
