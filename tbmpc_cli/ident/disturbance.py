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

import numpy as np

from tbmpc_cli.artifacts import load_json_artifact, write_json_artifact
from tbmpc_cli.errors import TbmpcError
from tbmpc_cli.ident.errors import IdentError
from tbmpc_cli.sets.polytope import Polytope

SCHEMA = "tbmpc.disturbance/1"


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
    try:
        W = Polytope.from_dict(raw, where=f"{art.path}: key 'W'")
    except TbmpcError:
        raise
    except (TypeError, ValueError, KeyError) as err:
        raise IdentError(f"{art.path}: key 'W': not a polytope {{'H', 'h'}} ({err}); regenerate it with `tbmpc hull`") from err
    if W.H.ndim != 2 or W.H.shape[1] != 3:
        raise IdentError(f"{art.path}: key 'W': expected a polytope in R^3 (H with 3 columns), got H of shape {W.H.shape}")
    if W.vertices is not None and not np.all(W.contains(np.asarray(W.vertices), tol=1e-7)):
        raise IdentError(f"{art.path}: key 'W': the listed vertices violate H w <= h; the file is inconsistent, regenerate it")
    return W
