"""The ingested dataset (its files ``dataset.npz`` + ``dataset.json``: :mod:`tbmpc_cli.stages.ingest`, docs/design.md §2).

Arrays on the uniform τ grid: for each axis ``a``: ``X_a`` (K×3: position,
velocity, tilt) and ``U_a`` (K); shared ``t`` (K, seconds from the grid start),
``segment`` (K, int, a new id after every gap) and ``valid`` (K, bool: usable
for identification). A residual k uses samples k and k+1 only when both are
valid and in the same segment (:meth:`Dataset.pair_mask`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from tbmpc_cli.core.errors import ArtifactError


AXES = ("x", "y")


@dataclass
class Dataset:
    t: np.ndarray
    segment: np.ndarray
    valid: np.ndarray
    X: dict[str, np.ndarray]
    U: dict[str, np.ndarray]
    tau: float
    meta: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None
    #: further (K,) arrays saved beside the standard keys, e.g. ``flags`` (bitmask, tbmpc_cli.logs.flags)
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.t)
        where = str(self.path) if self.path else "dataset"
        if self.segment.shape != (n,) or self.valid.shape != (n,):
            raise ArtifactError(f"{where}: 't', 'segment' and 'valid' must have the same length")
        if not self.X:
            raise ArtifactError(f"{where}: no axis arrays (X_x/U_x, X_y/U_y)")
        for a in self.X:
            if self.X[a].shape != (n, 3):
                raise ArtifactError(f"{where}: 'X_{a}' must be {n}×3, got {self.X[a].shape}")
            if self.U[a].shape != (n,):
                raise ArtifactError(f"{where}: 'U_{a}' must have length {n}, got {self.U[a].shape}")
            if not (np.all(np.isfinite(self.X[a])) and np.all(np.isfinite(self.U[a]))):
                raise ArtifactError(f"{where}: 'X_{a}' or 'U_{a}' contains NaN or Inf")

    @property
    def axes(self) -> list[str]:
        return [a for a in AXES if a in self.X]

    def pair_mask(self) -> np.ndarray:
        """(K−1,) bool: residual k (samples k, k+1) is usable."""
        return self.valid[:-1] & self.valid[1:] & (self.segment[:-1] == self.segment[1:])

    def pairs(self, axes: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stacked usable one-step pairs over ``axes``: (X_k (m×3), U_k (m,), X_{k+1} (m×3))."""
        mask = self.pair_mask()
        xs, us, xn = [], [], []
        for a in axes or self.axes:
            xs.append(self.X[a][:-1][mask])
            us.append(self.U[a][:-1][mask])
            xn.append(self.X[a][1:][mask])
        return np.vstack(xs), np.concatenate(us), np.vstack(xn)
