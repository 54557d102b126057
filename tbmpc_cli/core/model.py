"""``model.json``: the identified linear model (2) X⁺ = A X + B U + W (docs/design.md §2).

Minimal hand-written form (e.g. the paper's published model)::

    {"schema": "tbmpc.model/1", "tau": 0.05,
     "A": [[1, 0.049, 0.0524], [0, 0.97, 0.4294], [0, 0, 0.9389]],
     "B": [[0.005], [0.01], [0.0695]]}

``alpha``, ``beta``, ``n_samples`` and ``residual_rms`` are written by
``tbmpc identify`` and optional on input. ``B`` may be given as 3 numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from tbmpc_cli.core.artifacts import load_json_artifact, write_json_artifact

SCHEMA = "tbmpc.model/1"


@dataclass
class LinearModel:
    tau: float
    A: np.ndarray  # (3, 3)
    B: np.ndarray  # (3, 1)
    alpha: float | None = None
    beta: float | None = None
    n_samples: int = 0
    residual_rms: np.ndarray | None = None  # (3,)
    extra: dict[str, Any] = field(default_factory=dict)

    def payload(self) -> dict[str, Any]:
        doc: dict[str, Any] = {"tau": self.tau, "A": self.A, "B": self.B.reshape(3, 1), "n_samples": self.n_samples}
        if self.alpha is not None:
            doc["alpha"] = self.alpha
        if self.beta is not None:
            doc["beta"] = self.beta
        if self.residual_rms is not None:
            doc["residual_rms"] = self.residual_rms
        doc.update(self.extra)
        return doc


def save_model(path: str | Path, model: LinearModel, inputs: Sequence[str | Path] = ()) -> None:
    write_json_artifact(path, SCHEMA, model.payload(), inputs)


def load_model(path: str | Path) -> LinearModel:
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
        **opt,
    )
