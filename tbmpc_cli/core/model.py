"""The identified linear model (2) X⁺ = A X + B U + W (docs/design.md §2); its file is
``model.json`` (:mod:`tbmpc_cli.stages.identify`).

"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class LinearModel:
    """A, B of (2) for the sampling period τ, with how they were identified (α_id, β_id, fit)."""

    tau: float
    A: np.ndarray  # (3, 3)
    B: np.ndarray  # (3, 1)
    alpha: float | None = None
    beta: float | None = None
    n_samples: int = 0
    residual_rms: np.ndarray | None = None  # (3,)
    extra: dict[str, Any] = field(default_factory=dict)
    #: the provenance recorded in the file it was loaded from (``inputs``: path and sha256), else empty
    inputs: list[dict[str, Any]] = field(default_factory=list, compare=False, repr=False)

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
